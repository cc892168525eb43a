find_package(GTest REQUIRED)
include(GoogleTest)

# One GoogleTest program per module: tests/<module>/*.cpp, linked against vset_<module>.
function(vset_test module)
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/*.cpp)
  if(NOT sources OR NOT TARGET vset_${module})
    return()
  endif()
  add_executable(test_${module} ${sources})
  target_link_libraries(test_${module} PRIVATE vset_${module} ${ARGN} GTest::gtest_main GTest::gmock vset_warnings)
  target_compile_definitions(test_${module} PRIVATE VSET_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
                                                    VSET_BINARY_DIR="${CMAKE_BINARY_DIR}")
  gtest_discover_tests(test_${module} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS ${module})
endfunction()

vset_test(core)
vset_test(tracking)
vset_test(config)
vset_test(drivers)
vset_test(render)
vset_test(sinks)
vset_test(sim)
vset_test(daemon)
