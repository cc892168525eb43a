vset_library(vset_daemon daemon)
target_link_libraries(vset_daemon PUBLIC vset_drivers vset_render vset_sinks vset_sim PkgConfig::SYSTEMD)

# The built-in simulated studio is the example config file itself, compiled in, so the two can
# never disagree.
set(embedded_config ${CMAKE_SOURCE_DIR}/config/examples/studio-sim.toml)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${embedded_config})
file(READ ${embedded_config} VSET_EMBEDDED_CONFIG_TEXT)
configure_file(embedded_config.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/embedded_config.cpp @ONLY)
target_sources(vset_daemon PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/embedded_config.cpp)

add_executable(vsetd vsetd_main.cpp)
target_link_libraries(vsetd PRIVATE vset_daemon vset_warnings)
