find_package(benchmark REQUIRED)

# vset-bench: Google Benchmark timings of the per-field stages (bench/stages/*.cpp).
file(GLOB stage_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/stages/*.cpp)
if(stage_sources AND TARGET vset_daemon)
  add_executable(vset-bench ${stage_sources})
  target_link_libraries(vset-bench PRIVATE vset_daemon benchmark::benchmark benchmark::benchmark_main vset_warnings)
  target_compile_definitions(vset-bench PRIVATE VSET_SOURCE_DIR="${CMAKE_SOURCE_DIR}")  # the studio config
endif()

# vset-accuracy: the accuracy-versus-time table (bench/accuracy/*.cpp), printed as Markdown.
file(GLOB accuracy_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/accuracy/*.cpp)
if(accuracy_sources AND TARGET vset_daemon)
  add_executable(vset-accuracy ${accuracy_sources})
  target_link_libraries(vset-accuracy PRIVATE vset_daemon vset_warnings)
  # The default config it measures, and the build it reports in the table's header.
  string(TOUPPER "${CMAKE_BUILD_TYPE}" accuracy_build_type)
  target_compile_definitions(vset-accuracy PRIVATE VSET_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
                             VSET_BUILD_TYPE="${CMAKE_BUILD_TYPE}"
                             VSET_BUILD_FLAGS="${CMAKE_CXX_FLAGS} ${CMAKE_CXX_FLAGS_${accuracy_build_type}}")
  # Regenerates docs/accuracy-vs-time.md on this machine (run it when the machine is quiet).
  add_custom_target(accuracy-table
    COMMAND vset-accuracy --output ${CMAKE_SOURCE_DIR}/docs/accuracy-vs-time.md
    DEPENDS vset-accuracy
    USES_TERMINAL
    COMMENT "Measuring the accuracy-versus-time table into docs/accuracy-vs-time.md")
endif()
