vset_library(vset_daemon daemon)
target_link_libraries(vset_daemon PUBLIC vset_drivers vset_render vset_sinks vset_sim PkgConfig::SYSTEMD)
add_executable(vsetd vsetd_main.cpp)
target_link_libraries(vsetd PRIVATE vset_daemon vset_warnings)
