vset_library(vset_sim sim)
target_link_libraries(vset_sim PUBLIC vset_drivers vset_render)
add_executable(vset-sim vset_sim_main.cpp)
target_link_libraries(vset-sim PRIVATE vset_sim vset_warnings)
