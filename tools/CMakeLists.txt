# Command-line tools that are not part of the daemon.
#   vset-decode: prints captured device bytes as JSON lines (regression tests: tests/decode);
#   one tools/decode_<protocol>.cpp per protocol.
file(GLOB decode_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/decode_*.cpp)
add_executable(vset-decode vset_decode_main.cpp ${decode_sources})
target_link_libraries(vset-decode PRIVATE vset_drivers vset_warnings)

#   vset-grid: the tracking grid ([grid]) as a printable image and its geometry as JSON
#   (tests: tests/tools).
find_package(OpenCV REQUIRED COMPONENTS imgcodecs)
find_package(nlohmann_json REQUIRED)
add_executable(vset-grid vset_grid_main.cpp)
target_link_libraries(vset-grid PRIVATE vset_tracking opencv_imgcodecs nlohmann_json::nlohmann_json vset_warnings)

#   vsetctl: the running daemon's status through its control interface ([control]; tests:
#   tests/e2e/control_test.cpp). The address parser is the daemon's own, compiled in, so the
#   client does not link the whole daemon.
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
add_executable(vsetctl vsetctl_main.cpp ${CMAKE_SOURCE_DIR}/daemon/control_settings.cpp)
target_include_directories(vsetctl PRIVATE ${CMAKE_SOURCE_DIR})
target_link_libraries(vsetctl PRIVATE vset_config PkgConfig::HTTPLIB nlohmann_json::nlohmann_json vset_warnings)
