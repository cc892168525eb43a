vset_library(vset_drivers drivers)
target_link_libraries(vset_drivers PUBLIC vset_tracking vset_config)
target_include_directories(vset_drivers SYSTEM PUBLIC ${Boost_INCLUDE_DIRS})
target_link_libraries(vset_drivers PUBLIC Threads::Threads)
