#!/usr/bin/env bash
# Builds one libFuzzer target with clang (ASan + UBSan) and runs it for a bounded time.
#
#   tests/fuzz/run_fuzz.sh TARGET SECONDS BUILD_DIR [SOURCE_DIR]
#
# TARGET is one of the cases below (tests/fuzz/<TARGET>_fuzz.cpp). The binary, the growing corpus and any
# crash artifacts go under BUILD_DIR/fuzz/; the checked-in seeds in tests/fuzz/corpus/<TARGET>/
# are read, never written. SOURCE_DIR defaults to the repository holding this script.
# Environment: CLANGXX (default clang++), FUZZ_JOBS (parallel compiles, default 2), FUZZ_TOML
# (shared or header, below).
#
# Exit status: 0 clean run, 77 skipped (no clang++ or no libFuzzer runtime), anything else a
# build failure or a finding (the sanitizer report and the reproducer's hex are printed).
set -euo pipefail

if [[ $# -lt 3 || $# -gt 4 ]]; then
    echo "usage: $0 TARGET SECONDS BUILD_DIR [SOURCE_DIR]" >&2
    exit 2
fi
target=$1
seconds=$2
build_dir=$3
src=${4:-$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)}
cxx=${CLANGXX:-clang++}
jobs=${FUZZ_JOBS:-2}

# shellcheck disable=SC2054  # the commas are the compiler's, in one -fsanitize= argument
common=(-std=c++20 -O1 -g -fno-omit-frame-pointer -fsanitize=fuzzer,address,undefined
        -fno-sanitize-recover=undefined -I"$src")
# toml++ as the project links it: Debian's shared library (uninstrumented, so the fuzzer sees
# coverage in our code only). FUZZ_TOML=header compiles toml++ into the fuzzer instead: its parser
# is then instrumented and sanitized too, for deeper runs by hand (slower to build).
if [[ ${FUZZ_TOML:-shared} == header ]]; then
    # toml++'s internal asserts compiled out, as in the shipped library (3.3.0 asserts on "[/a]",
    # which it then reports as a proper parse error).
    # -fno-sanitize=unreachable: 3.3.0 reaches TOML_UNREACHABLE for many non-ASCII characters
    # outside strings (is_non_ascii_horizontal_whitespace; upstream marzer/tomlplusplus#295).
    toml=(-DTOML_HEADER_ONLY=1 '-DTOML_ASSERT(expr)=static_assert(true)' -fno-sanitize=unreachable)
    toml_lib=()
else
    toml=(-DTOML_HEADER_ONLY=0 -DTOML_SHARED_LIB=1)
    toml_lib=(-ltomlplusplus)
fi
case $target in
    freed)
        sources=(tests/fuzz/freed_fuzz.cpp drivers/freed.cpp)
        defines=()
        libs=()
        run_flags=(-max_len=128)
        ;;
    config)
        sources=(tests/fuzz/config_fuzz.cpp config/reader.cpp config/diff.cpp
                 drivers/freed_udp.cpp drivers/udp_listener.cpp drivers/freed_sample.cpp drivers/freed.cpp drivers/udp_socket.cpp
                 drivers/freed_profile.cpp drivers/sample_publisher.cpp drivers/source_settings.cpp
                 drivers/named_counters.cpp drivers/serial_port.cpp
                 tracking/lens.cpp tracking/camera.cpp tracking/arrival_dejitter.cpp tracking/mount.cpp core/time.cpp)
        defines=("${toml[@]}")
        libs=("${toml_lib[@]}" -pthread)
        run_flags=(-max_len=4096 -dict="$src/tests/fuzz/config.dict")
        ;;
    hid)
        sources=(tests/fuzz/hid_fuzz.cpp drivers/hid_report.cpp tracking/device_clock.cpp config/reader.cpp config/diff.cpp core/time.cpp)
        defines=("${toml[@]}")
        libs=("${toml_lib[@]}")
        run_flags=(-max_len=64)
        ;;
    opentrackio)
        # nlohmann-json is header-only (/usr/include/nlohmann): compiled in, instrumented.
        sources=(tests/fuzz/opentrackio_fuzz.cpp drivers/opentrackio.cpp tracking/camera.cpp)
        defines=()
        libs=()
        run_flags=(-max_len=4096)
        ;;
    modbus)
        # The RTU scanner, TCP ADU parser and register decoder (the map's config reader needs toml++).
        sources=(tests/fuzz/modbus_fuzz.cpp drivers/modbus_map.cpp config/reader.cpp config/diff.cpp)
        defines=("${toml[@]}")
        libs=("${toml_lib[@]}")
        run_flags=(-max_len=600)
        ;;
    slcan)
        # The slcan / candump line codecs and the CANopen (CiA 406) frame codec.
        sources=(tests/fuzz/slcan_fuzz.cpp drivers/slcan.cpp drivers/cia406.cpp)
        defines=()
        libs=()
        run_flags=(-max_len=256)
        ;;
    gltf)
        # tinygltf and Embree are Debian's shared libraries (uninstrumented): the fuzzer sees
        # coverage in vset's reading of what tinygltf parsed.
        sources=(tests/fuzz/gltf_fuzz.cpp render/gltf_set.cpp tracking/camera.cpp)
        defines=(-isystem /usr/include/opencv4)
        libs=(-ltinygltf -lembree3 -lopencv_core)
        run_flags=(-max_len=4096)
        ;;
    flock)
        sources=(tests/fuzz/flock_fuzz.cpp drivers/flock_of_birds.cpp)
        defines=()
        libs=()
        run_flags=(-max_len=512)
        ;;
    *)
        echo "run_fuzz.sh: unknown target '$target' (see the cases above)" >&2
        exit 2
        ;;
esac

out=$build_dir/fuzz
obj=$out/obj/$target
mkdir -p "$obj" "$out/corpus/$target" "$out/artifacts"

# Skip, not fail, where clang or its fuzzer runtime is missing: probe with a trivial fuzzer.
if ! command -v "$cxx" >/dev/null 2>&1; then
    echo "SKIP: $cxx not found; install clang to run the fuzz tests"
    exit 77
fi
probe=$out/probe-$target  # per target: ctest -j runs both at once
printf 'extern "C" int LLVMFuzzerTestOneInput(const unsigned char*, unsigned long) { return 0; }\n' >"$probe.cpp"
if ! "$cxx" -fsanitize=fuzzer,address,undefined "$probe.cpp" -o "$probe" >"$probe.log" 2>&1; then
    echo "SKIP: $cxx cannot link -fsanitize=fuzzer,address,undefined (no libFuzzer/sanitizer runtime?):"
    cat "$probe.log"
    exit 77
fi

# Build: one object per source, FUZZ_JOBS at a time, then link.
start=$(date +%s)
compile() {  # source object
    "$cxx" "${common[@]}" "${defines[@]}" -c "$src/$1" -o "$2"
}
pids=()
objects=()
status=0
for s in "${sources[@]}"; do
    o=$obj/$(echo "$s" | tr / _).o
    objects+=("$o")
    compile "$s" "$o" &
    pids+=($!)
    if (( ${#pids[@]} >= jobs )); then
        wait "${pids[0]}" || status=1
        pids=("${pids[@]:1}")
    fi
done
for p in "${pids[@]}"; do
    wait "$p" || status=1
done
if (( status != 0 )); then
    echo "FAIL: compiling the $target fuzzer" >&2
    exit 1
fi
bin=$out/${target}_fuzz
"$cxx" "${common[@]}" "${objects[@]}" "${libs[@]}" -o "$bin"
built=$(date +%s)
echo "built $bin in $((built - start)) s"

# Run. New inputs go to the first corpus directory (in the build tree), seeds come second.
log=$out/$target.log
# handle_sigill/handle_abort: a trapped invariant or an escaping exception prints its stack.
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:handle_sigill=1:handle_abort=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
set +e
"$bin" "$out/corpus/$target" "$src/tests/fuzz/corpus/$target" \
    -max_total_time="$seconds" -seed=1 -timeout=10 -error_exitcode=1 -timeout_exitcode=1 -rss_limit_mb=2048 -print_final_stats=1 \
    -artifact_prefix="$out/artifacts/$target-" "${run_flags[@]}" >"$log" 2>&1
rc=$?
set -e
echo "ran for $(( $(date +%s) - built )) s, exit $rc (log: $log)"

# The CI log keeps the summary: the last status line and libFuzzer's final stats.
grep -E '^#[0-9]+' "$log" | tail -n 1 || true
grep -E '^stat::' "$log" || true

if (( rc != 0 )); then
    echo "FINDING in the $target fuzzer; the report:"
    grep -v -E '^#[0-9]+' "$log" | tail -n 80
    grep -o -E "Test unit written to [^ ]+" "$log" | awk '{print $5}' | while read -r a; do
        echo "reproducer $a ($(stat -c %s "$a") bytes), hex:"
        od -An -tx1 -v "$a" | tr -s ' \n' ' '
        echo
        echo "replay: $bin $a"
    done
    exit 1
fi
