find_package(benchmark REQUIRED)

# vset-bench: Google Benchmark timings of the per-field stages (bench/stages/*.cpp).
file(GLOB stage_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/stages/*.cpp)
if(stage_sources AND TARGET vset_daemon)
  add_executable(vset-bench ${stage_sources})
  target_link_libraries(vset-bench PRIVATE vset_daemon benchmark::benchmark benchmark::benchmark_main vset_warnings)
endif()

# vset-accuracy: the accuracy-versus-time table (bench/accuracy/*.cpp), printed as Markdown.
file(GLOB accuracy_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/accuracy/*.cpp)
if(accuracy_sources AND TARGET vset_daemon)
  add_executable(vset-accuracy ${accuracy_sources})
  target_link_libraries(vset-accuracy PRIVATE vset_daemon vset_warnings)
endif()
