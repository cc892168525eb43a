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

# Ascension Flock of Birds serial streams; the profile picks the record layout (captures made by
# make_captures.py, expectations checked against reference_decoder.py flock CAPTURE PROFILE).
vset_decode_test(flock_angles flock stream)
vset_decode_test(flock_quaternion flock stream 0 --profile position-quaternion)
vset_decode_test(flock_group flock stream 0 --profile position-angles-group)
vset_decode_test(flock_quaternion_group_extended flock stream 0 --profile position-quaternion-group-extended)
if(Python3_Interpreter_FOUND)
  foreach(pair "angles;position-angles" "quaternion;position-quaternion" "group;position-angles-group"
               "quaternion_group_extended;position-quaternion-group-extended")
    list(GET pair 0 tag)
    list(GET pair 1 profile)
    add_test(NAME decode_flock_${tag}_reference
             COMMAND sh -c "${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/reference_decoder.py flock \
${CMAKE_CURRENT_SOURCE_DIR}/captures/flock_${tag}.bin ${profile} | diff -u ${CMAKE_CURRENT_SOURCE_DIR}/expected/flock_${tag}.jsonl -")
    set_tests_properties(decode_flock_${tag}_reference PROPERTIES LABELS decode TIMEOUT 30)
  endforeach()
endif()

# OpenTrackIO datagrams: header rejections, duplicates, segments out of order, abandoned and
# stale segments, JSON and CBOR payloads (captures made by make_captures.py; expectations checked
# against reference_decoder.py opentrackio CAPTURE [CHECKSUM VARIANT]).
vset_decode_test(opentrackio_datagrams opentrackio datagrams)
vset_decode_test(opentrackio_swapped opentrackio datagrams)
vset_decode_test_as(opentrackio_swapped_profile opentrackio_swapped_profile opentrackio_swapped opentrackio datagrams 0
                    --profile fletcher16-swapped)
vset_decode_test(opentrackio_truncated opentrackio datagrams 1)
if(Python3_Interpreter_FOUND)
  foreach(triple "datagrams;datagrams;fletcher16" "swapped;swapped;fletcher16" "truncated;truncated;fletcher16"
                 "swapped_profile;swapped;fletcher16-swapped")
    list(GET triple 0 expected)
    list(GET triple 1 capture)
    list(GET triple 2 variant)
    add_test(NAME decode_opentrackio_${expected}_reference
             COMMAND sh -c "${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/reference_decoder.py opentrackio \
${CMAKE_CURRENT_SOURCE_DIR}/captures/opentrackio_${capture}.bin ${variant} | diff -u ${CMAKE_CURRENT_SOURCE_DIR}/expected/opentrackio_${expected}.jsonl -")
    set_tests_properties(decode_opentrackio_${expected}_reference PROPERTIES LABELS decode TIMEOUT 30)
  endforeach()
endif()

# Modbus: an RTU byte stream (both directions, frames found by CRC-16) and Modbus TCP ADUs as
# datagram records, each also decoded through the register map captures/modbus_map.toml; made by
# make_captures.py, expectations checked against modbus_reference.py (reference_decoder.py
# modbus-rtu|modbus-tcp CAPTURE [MAP]).
vset_decode_test(modbus_rtu modbus rtu)
vset_decode_test(modbus_tcp modbus tcp-datagrams)
vset_decode_test_as(modbus_rtu_axes modbus_rtu_axes modbus_rtu modbus rtu 0
                    --config ${CMAKE_CURRENT_SOURCE_DIR}/captures/modbus_map.toml)
vset_decode_test_as(modbus_tcp_axes modbus_tcp_axes modbus_tcp modbus tcp-datagrams 0
                    --config ${CMAKE_CURRENT_SOURCE_DIR}/captures/modbus_map.toml)
if(Python3_Interpreter_FOUND)
  foreach(pair "rtu;" "tcp;" "rtu_axes;${CMAKE_CURRENT_SOURCE_DIR}/captures/modbus_map.toml"
               "tcp_axes;${CMAKE_CURRENT_SOURCE_DIR}/captures/modbus_map.toml")
    list(GET pair 0 expected)
    list(GET pair 1 map)
    string(REGEX REPLACE "_axes$" "" capture ${expected})
    add_test(NAME decode_modbus_${expected}_reference
             COMMAND sh -c "${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/reference_decoder.py modbus-${capture} \
${CMAKE_CURRENT_SOURCE_DIR}/captures/modbus_${capture}.bin ${map} | diff -u ${CMAKE_CURRENT_SOURCE_DIR}/expected/modbus_${expected}.jsonl -")
    set_tests_properties(decode_modbus_${expected}_reference PROPERTIES LABELS decode TIMEOUT 30)
  endforeach()
endif()

# CAN: an slcan (Lawicel ASCII) serial stream of a CANopen encoder bus, and the same kind of frames
# as candump -L log lines (also read through --protocol slcan --format candump); made by
# make_captures.py, expectations checked against slcan_reference.py (reference_decoder.py
# slcan|candump CAPTURE), and the candump capture against can-utils' log2asc.
vset_decode_test(slcan_stream slcan stream)
vset_decode_test(canopen_candump candump log)
vset_decode_test_as(canopen_candump_as_slcan canopen_candump canopen_candump slcan candump 0)
if(Python3_Interpreter_FOUND)
  foreach(pair "slcan_stream;slcan" "canopen_candump;candump")
    list(GET pair 0 capture)
    list(GET pair 1 format)
    add_test(NAME decode_${capture}_reference
             COMMAND sh -c "${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/reference_decoder.py ${format} \
${CMAKE_CURRENT_SOURCE_DIR}/captures/${capture}.bin | diff -u ${CMAKE_CURRENT_SOURCE_DIR}/expected/${capture}.jsonl -")
    set_tests_properties(decode_${capture}_reference PROPERTIES LABELS decode TIMEOUT 30)
  endforeach()
  add_test(NAME decode_canopen_candump_log2asc
           COMMAND ${Python3_EXECUTABLE} -B ${CMAKE_CURRENT_SOURCE_DIR}/slcan_reference.py log2asc
                   ${CMAKE_CURRENT_SOURCE_DIR}/captures/canopen_candump.bin)
  set_tests_properties(decode_canopen_candump_log2asc PROPERTIES LABELS decode TIMEOUT 30 SKIP_RETURN_CODE 77)
endif()
