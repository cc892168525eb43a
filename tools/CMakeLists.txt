# Command-line tools that are not part of the daemon.
#   vset-decode: prints captured device bytes as JSON lines (regression tests: tests/decode).
add_executable(vset-decode vset_decode_main.cpp)
target_link_libraries(vset-decode PRIVATE vset_drivers vset_warnings)
