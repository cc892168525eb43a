# libFuzzer targets for the parsers (tests/fuzz/*_fuzz.cpp), built with clang (ASan + UBSan) by
# run_fuzz.sh and run for a short, fixed time, so CI keeps them compiling and finding nothing.
# Skipped (exit 77) where clang++ or its fuzzer runtime is missing. Longer runs by hand:
#   tests/fuzz/run_fuzz.sh config 600 build/release
find_program(VSET_FUZZ_CLANGXX NAMES clang++ clang++-19 clang++-18 clang++-17 clang++-16 clang++-15 clang++-14
             DOC "clang++ for the libFuzzer targets (tests/fuzz)")
set(VSET_FUZZ_SECONDS 10 CACHE STRING "How long each fuzz test runs, in seconds")

foreach(target freed config hid opentrackio modbus slcan flock gltf)
  add_test(NAME fuzz_${target}
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_fuzz.sh ${target} ${VSET_FUZZ_SECONDS} ${CMAKE_BINARY_DIR}
                   ${CMAKE_SOURCE_DIR})
  set_tests_properties(fuzz_${target} PROPERTIES TIMEOUT 300 SKIP_RETURN_CODE 77 LABELS fuzz)
  if(VSET_FUZZ_CLANGXX)
    set_tests_properties(fuzz_${target} PROPERTIES ENVIRONMENT CLANGXX=${VSET_FUZZ_CLANGXX})
  endif()
endforeach()
