# Command-line tools that are not part of the daemon.
#   vset-decode: prints captured device bytes as JSON lines (regression tests: tests/decode);
#   one tools/decode_<protocol>.cpp per protocol.
file(GLOB decode_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/decode_*.cpp)
add_executable(vset-decode vset_decode_main.cpp ${decode_sources})
target_link_libraries(vset-decode PRIVATE vset_drivers vset_warnings)
