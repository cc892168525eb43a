find_package(GTest REQUIRED)
find_package(nlohmann_json REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)  # the tests' HTTP client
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
vset_test(render vset_sim)  # keyers are judged against the simulated camera's ground truth
vset_test(sinks)
vset_test(sim vset_render)  # the grid source tests mask the talent with the real keyer
vset_test(daemon vset_testing PkgConfig::HTTPLIB vset_counting_malloc)

# Helpers for tests that run the real programs (tests/e2e/process.hpp, y4m_reader.hpp).
add_library(vset_testing STATIC e2e/process.cpp e2e/y4m_reader.cpp)
target_include_directories(vset_testing PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/e2e)
target_link_libraries(vset_testing PUBLIC vset_core PRIVATE vset_warnings)
target_compile_definitions(vset_testing PRIVATE VSET_BINARY_DIR="${CMAKE_BINARY_DIR}")

# The command-line tools, run as processes (tests/tools/*.cpp): vset-grid; vsetctl against an
# in-process server that renders a known status with the daemon's own code.
add_executable(test_tools tools/vset_grid_test.cpp tools/vsetctl_test.cpp)
target_link_libraries(test_tools PRIVATE vset_tracking vset_daemon vset_testing opencv_imgcodecs
                                         nlohmann_json::nlohmann_json PkgConfig::HTTPLIB GTest::gtest_main vset_warnings)
add_dependencies(test_tools vset-grid vsetctl)
gtest_discover_tests(test_tools DISCOVERY_TIMEOUT 60 PROPERTIES LABELS tools)

if(TARGET test_daemon)
  add_dependencies(test_daemon vsetd vset-sim)
endif()

# End to end: the daemon against the simulator, as separate processes, judged against ground
# truth. Serial, because the point is a field loop that holds its timing.
file(GLOB e2e_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/e2e/*_test.cpp)
add_executable(test_e2e ${e2e_sources})
target_link_libraries(test_e2e PRIVATE vset_daemon vset_testing nlohmann_json::nlohmann_json PkgConfig::HTTPLIB
                               GTest::gtest_main vset_warnings)
target_compile_definitions(test_e2e PRIVATE VSET_SOURCE_DIR="${CMAKE_SOURCE_DIR}" VSET_BINARY_DIR="${CMAKE_BINARY_DIR}")
add_dependencies(test_e2e vsetd vset-sim vsetctl)
gtest_discover_tests(test_e2e DISCOVERY_TIMEOUT 60 PROPERTIES LABELS e2e RUN_SERIAL TRUE TIMEOUT 300)

# The soak (tools/soak.sh): an hour of fields at 59.94 with the simulated studio (215,784), zero
# missed fields and flat memory. Not a ctest entry (an hour): `ninja -C build/release soak`
# writes build/release/soak/result.txt.
add_custom_target(soak COMMAND ${CMAKE_SOURCE_DIR}/tools/soak.sh ${CMAKE_BINARY_DIR} 3600 ${CMAKE_BINARY_DIR}/soak
                  DEPENDS vsetd USES_TERMINAL VERBATIM)

# Kernel-tier programs of their own (tests/kernel/*.cpp): tests that need a kernel driver and the
# daemon's wiring together (vivid capture as the live input through the key). They skip on the
# host; the kernel_tier test below runs them in the guest.
file(GLOB kernel_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/kernel/*.cpp)
add_executable(test_kernel ${kernel_sources})
target_link_libraries(test_kernel PRIVATE vset_daemon vset_testing nlohmann_json::nlohmann_json GTest::gtest_main
                                          vset_warnings)
target_compile_definitions(test_kernel PRIVATE VSET_BINARY_DIR="${CMAKE_BINARY_DIR}")
add_dependencies(test_kernel vsetd)
gtest_discover_tests(test_kernel DISCOVERY_TIMEOUT 60 PROPERTIES LABELS kernel_guest)

# The systemd units, checked offline: the single daemon, one instance of the per-camera template,
# and that the two differ only in the instance's names.
add_test(NAME systemd_unit COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/systemd/check_unit.sh
                                   ${CMAKE_SOURCE_DIR}/systemd/vsetd.service $<TARGET_FILE:vsetd>
                                   ${CMAKE_SOURCE_DIR}/packaging/man)
add_test(NAME systemd_template_unit COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/systemd/check_unit.sh
                                            ${CMAKE_SOURCE_DIR}/systemd/vsetd@.service $<TARGET_FILE:vsetd>
                                            ${CMAKE_SOURCE_DIR}/packaging/man cam1)
add_test(NAME systemd_units_agree COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/systemd/units_agree.sh
                                          ${CMAKE_SOURCE_DIR}/systemd/vsetd.service
                                          ${CMAKE_SOURCE_DIR}/systemd/vsetd@.service)
set_tests_properties(systemd_unit systemd_template_unit systemd_units_agree PROPERTIES SKIP_RETURN_CODE 77
                     LABELS systemd)

# The Debian package (packaging/): cpack from this build tree's install rules, then its fields,
# files, lintian, man pages, and the units and maintainer scripts in a throwaway root. It needs the
# programs built (CI builds everything first).
add_test(NAME debian_package COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/packaging/check_package.sh
                                     ${CMAKE_BINARY_DIR}/CPackConfig.cmake ${PROJECT_VERSION})
set_tests_properties(debian_package PROPERTIES SKIP_RETURN_CODE 77 LABELS package TIMEOUT 300)
add_subdirectory(fuzz)
add_subdirectory(decode)

# The kernel tier (tests/kernel/run_guest.sh): the tests whose drivers this machine's kernel lacks
# (SocketCAN on vcan, HID through uhid/hidraw, V4L2 on vivid) run inside Debian's own kernel under
# qemu, in one boot. Every selected test must PASS there (a skip is a failure); skipped only where
# qemu cannot run. Serial: software emulation needs both cores to finish in a few minutes.
add_test(NAME kernel_tier
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/kernel/run_guest.sh ${CMAKE_BINARY_DIR}/kernel-tier
                 $<TARGET_FILE:test_drivers> "SocketCan*"
                 $<TARGET_FILE:test_sim> "CanEncoderDevice.SocketCan*:HidDevice.*"
                 $<TARGET_FILE:test_kernel> "*VividCapture*"
                 # Last: after a write() producer, v4l2loopback stays in that producer's format
                 # until the module is reloaded, so the sink's write() case must end the boot.
                 $<TARGET_FILE:test_sinks> "V4l2*:*VividLoop.*:VividOutput.*:*V4l2LoopbackReadback.*")
set_tests_properties(kernel_tier PROPERTIES LABELS kernel SKIP_RETURN_CODE 77 TIMEOUT 600 RUN_SERIAL TRUE)

# Issue 10: the steady state allocates nothing per field (tests/alloc). The program replaces
# malloc to count allocations, so it is a program of its own.
# The counter (a replaced malloc) is a library of its own, so test_daemon's no-allocation checks
# use the same one.
add_library(vset_counting_malloc STATIC alloc/counting_malloc.cpp)
target_link_libraries(vset_counting_malloc PRIVATE vset_warnings ${CMAKE_DL_LIBS})
add_executable(test_alloc alloc/steady_state_test.cpp)
target_link_libraries(test_alloc PRIVATE vset_render vset_sim vset_config vset_counting_malloc GTest::gtest_main
                                         vset_warnings)
target_compile_definitions(test_alloc PRIVATE VSET_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
gtest_discover_tests(test_alloc DISCOVERY_TIMEOUT 60 PROPERTIES LABELS alloc)
