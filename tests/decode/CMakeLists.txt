# Decoder regressions, gpsd style: vset-decode replays each checked-in capture and its output is
# diffed against the checked-in expectation (see README.md here). One test per capture:
#   vset_decode_test(<capture file, without .bin> <protocol> <format> [expected exit status
#                    [vset-decode options...]])
#   vset_decode_test_as(<test name> <expected file, without .jsonl> <capture> <protocol> <format>
#                       <expected exit status> [vset-decode options...]): the same capture decoded
#                       another way (a --profile, a --config)
function(vset_decode_test_as name expected capture protocol format expected_status)
  add_test(NAME decode_${name}
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_decode_test.sh $<TARGET_FILE:vset-decode> ${protocol} ${format}
                   ${CMAKE_CURRENT_SOURCE_DIR}/captures/${capture}.bin
                   ${CMAKE_CURRENT_SOURCE_DIR}/expected/${expected}.jsonl ${expected_status} ${ARGN})
  set_tests_properties(decode_${name} PROPERTIES LABELS decode TIMEOUT 30)
endfunction()
function(vset_decode_test capture protocol format)
  set(expected_status 0)
  if(ARGC GREATER 3)
    set(expected_status ${ARGV3})
  endif()
  set(options ${ARGN})
  if(options)
    list(REMOVE_AT options 0)
  endif()
  add_test(NAME decode_${capture}
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_decode_test.sh $<TARGET_FILE:vset-decode> ${protocol} ${format}
                   ${CMAKE_CURRENT_SOURCE_DIR}/captures/${capture}.bin
                   ${CMAKE_CURRENT_SOURCE_DIR}/expected/${capture}.jsonl ${expected_status} ${options})
  set_tests_properties(decode_${capture} PROPERTIES LABELS decode TIMEOUT 30)
endfunction()

vset_decode_test(freed_datagrams freed datagrams)
vset_decode_test(freed_stream freed stream)
vset_decode_test(freed_datagrams_truncated freed datagrams 1)
vset_decode_test_as(freed_datagrams_sony freed_datagrams_sony freed_datagrams freed datagrams 0 --profile sony)
vset_decode_test_as(freed_datagrams_zcam freed_datagrams_zcam freed_datagrams freed datagrams 0 --profile z-cam)

# The expectations themselves, against an independent decoder written from the protocol
# reference in Python (not from the C++ codec).
find_package(Python3 COMPONENTS Interpreter)
if(Python3_Interpreter_FOUND)
  foreach(pair "freed_datagrams;datagrams" "freed_stream;stream")
    list(GET pair 0 capture)
    list(GET pair 1 format)
    add_test(NAME decode_${capture}_reference
             COMMAND sh -c "${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/reference_decoder.py ${format} \
${CMAKE_CURRENT_SOURCE_DIR}/captures/${capture}.bin | diff -u ${CMAKE_CURRENT_SOURCE_DIR}/expected/${capture}.jsonl -")
    set_tests_properties(decode_${capture}_reference PROPERTIES LABELS decode TIMEOUT 30)
  endforeach()
  foreach(pair "sony;sony" "zcam;z-cam")
    list(GET pair 0 tag)
    list(GET pair 1 profile)
    add_test(NAME decode_freed_datagrams_${tag}_reference
             COMMAND sh -c "${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/reference_decoder.py datagrams \
${CMAKE_CURRENT_SOURCE_DIR}/captures/freed_datagrams.bin ${profile} | diff -u ${CMAKE_CURRENT_SOURCE_DIR}/expected/freed_datagrams_${tag}.jsonl -")
    set_tests_properties(decode_freed_datagrams_${tag}_reference PROPERTIES LABELS decode TIMEOUT 30)
  endforeach()
endif()

# USB HID reports through a report layout (captures/hid_layout.toml).
vset_decode_test(hid_reports hid datagrams 0 --config ${CMAKE_CURRENT_SOURCE_DIR}/captures/hid_layout.toml)
if(Python3_Interpreter_FOUND)
  add_test(NAME decode_hid_reports_reference
           COMMAND sh -c "${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/reference_decoder.py hid \
${CMAKE_CURRENT_SOURCE_DIR}/captures/hid_reports.bin | diff -u ${CMAKE_CURRENT_SOURCE_DIR}/expected/hid_reports.jsonl -")
  set_tests_properties(decode_hid_reports_reference PROPERTIES LABELS decode TIMEOUT 30)
endif()
