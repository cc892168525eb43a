#!/usr/bin/env bash
# The soak test (issue 8): vsetd with the simulated studio (config/examples/studio-sim.toml:
# 1080i59.94, the synthetic green-screen camera, a simulated FreeD head over UDP) for one hour of
# fields, 215,784 at 59.94, with zero missed fields and flat memory. Not part of ctest: run it as
#   ninja -C build/release soak              (the whole hour)
#   tools/soak.sh BUILD_DIR [SECONDS] [OUT_DIR]
# It samples GET /status and /proc/PID/status every 30 s into OUT_DIR/samples.csv and writes
# OUT_DIR/result.txt: PASS when the loop delivered every field of the run (delivered equals
# last_index - first_index + 1, at least the fields the duration holds), skipped none, and the
# resident set grew by at most the tolerance between the first sample after the warm-up (60 s)
# and the end. Late fields (finished after their deadline but delivered) are reported, not
# failed on: on a shared machine they measure the machine. The load average goes in the result.
# Exit code: 0 PASS, 1 FAIL, 2 could not run.
#   tools/soak.sh --result BUILD_DIR SECONDS OUT_DIR   (the result of a run again, from its files)
# The body is in functions, so bash has read all of it before anything runs (editing the script
# during an hour-long run must not change what the run does).
set -u
run() {

mkdir -p "$out" || exit 2
# A copy: a rebuild during the hour must not swap the binary under the running daemon.
cp "$build/daemon/vsetd" "$out/vsetd" || exit 2
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
control_port=$(free_port)
freed_port=$(free_port)
# The studio-sim example on ports of its own (another run on the machine may hold 40000).
sed "s/port = 40000/port = $freed_port/" "$here/config/examples/studio-sim.toml" >"$out/soak.toml"
printf '\n[control]\nlisten = "127.0.0.1:%s"\npublish_ms = 100\n' "$control_port" >>"$out/soak.toml"
# VSET_SOAK_REALTIME=N: the field loop SCHED_FIFO at N ([run] realtime_priority), as a studio runs it.
if [ -n "${VSET_SOAK_REALTIME:-}" ]; then
    sed -i "s/^\[run\]\$/[run]\nrealtime_priority = $VSET_SOAK_REALTIME/" "$out/soak.toml"
fi

fields_expected=$(python3 -c "print(int($seconds * 60000 / 1001))")
"$out/vsetd" --config "$out/soak.toml" --duration "$((seconds + 1))" >"$out/vsetd.out" 2>"$out/vsetd.err" &
pid=$!
started=$(date -u +%FT%TZ)
echo "soak: vsetd pid $pid, $seconds s ($fields_expected fields), status on 127.0.0.1:$control_port, in $out"
echo "elapsed_s,delivered,late,skipped,first_index,last_index,rss_kb,load1" >"$out/samples.csv"

status() { curl -s --max-time 5 "http://127.0.0.1:$control_port/status"; }
rss_kb() { awk '/^VmRSS:/ {print $2}' "/proc/$pid/status" 2>/dev/null; }
t0=$(date +%s)
last=""
baseline_rss=""
while kill -0 "$pid" 2>/dev/null; do
    sleep "$period_s" &
    wait $!
    now=$(( $(date +%s) - t0 ))
    j=$(status) || continue
    [ -n "$j" ] || continue
    r=$(rss_kb)
    [ -n "$r" ] || continue
    line=$(jq -r --arg t "$now" --arg r "$r" --arg l "$(cut -d' ' -f1 /proc/loadavg)" \
        '[$t, .fields.delivered, .fields.late, .fields.skipped, .fields.first_index, .fields.last_index, $r, $l] | @csv' \
        <<<"$j" | tr -d '"')
    echo "$line" >>"$out/samples.csv"
    last=$line
    if [ -z "$baseline_rss" ] && [ "$now" -ge "$warmup_s" ]; then
        baseline_rss=$r
    fi
done
wait "$pid"
echo $? >"$out/vsetd.rc"
}

result() {
rc=$(cat "$out/vsetd.rc" 2>/dev/null || echo 2)
fields_expected=$(python3 -c "print(int($seconds * 60000 / 1001))")
started=$(stat -c %y "$out/soak.toml" | cut -d. -f1)
last=$(tail -n +2 "$out/samples.csv" | tail -1)
baseline_rss=$(awk -F, -v w="$warmup_s" 'NR > 1 && $1 >= w {print $7; exit}' "$out/samples.csv")
load_mean=$(awk -F, 'NR > 1 {s += $8; n++; if ($8 > m) m = $8} END {if (n) printf "%.1f (max %.1f)", s / n, m}' "$out/samples.csv")

# The final counts come from the daemon's own end-of-run summary ("vsetd: ..., N fields delivered
# in S s (fields A..B), L late, K skipped"); the memory from the samples.
summary=$(grep -E '^vsetd: .* fields delivered' "$out/vsetd.out" | tail -1)
delivered=$(sed -nE 's/.* ([0-9]+) fields delivered.*/\1/p' <<<"$summary")
first=$(sed -nE 's/.*\(fields (-?[0-9]+)\.\.(-?[0-9]+)\).*/\1/p' <<<"$summary")
last_index=$(sed -nE 's/.*\(fields (-?[0-9]+)\.\.(-?[0-9]+)\).*/\2/p' <<<"$summary")
late=$(sed -nE 's/.*, ([0-9]+) late,.*/\1/p' <<<"$summary")
skipped=$(sed -nE 's/.* ([0-9]+) skipped.*/\1/p' <<<"$summary")
IFS=, read -r _ _ _ _ _ _ end_rss _ <<<"$last"
contiguous=$(( ${last_index:-0} - ${first:-0} + 1 ))
growth=$(( ${end_rss:-0} - ${baseline_rss:-0} ))
verdict=PASS
why=""
[ "$rc" -eq 0 ] || { verdict=FAIL; why+=" vsetd exited $rc;"; }
[ -n "$delivered" ] || { verdict=FAIL; why+=" no end-of-run summary;"; delivered=0; }
[ "${skipped:-1}" -eq 0 ] || { verdict=FAIL; why+=" $skipped fields skipped;"; }
[ "$delivered" -ge "$fields_expected" ] || { verdict=FAIL; why+=" delivered $delivered < $fields_expected;"; }
[ "$delivered" -eq "$contiguous" ] || { verdict=FAIL; why+=" $delivered delivered in a span of $contiguous;"; }
[ -n "$baseline_rss" ] || { verdict=FAIL; why+=" no memory sample after the warm-up;"; baseline_rss=0; }
[ "$growth" -le "$rss_tolerance_kb" ] || { verdict=FAIL; why+=" RSS grew $growth kB > $rss_tolerance_kb kB;"; }
{
    echo "soak $verdict${why:+:$why}"
    echo "started $started, result written $(date -u +%FT%TZ), $seconds s at 59.94 (1080i59.94, studio-sim)$(grep -q realtime_priority "$out/soak.toml" && echo ', field loop SCHED_FIFO')"
    echo "fields delivered $delivered (expected at least $fields_expected), skipped ${skipped:-?}, late ${late:-?}"
    echo "fields ${first:-?}..${last_index:-?}: $contiguous in that span"
    echo "RSS after ${warmup_s} s warm-up ${baseline_rss} kB, at the end ${end_rss:-?} kB, growth $growth kB" \
        "(tolerance $rss_tolerance_kb kB)"
    echo "load average (1 min) over the run: mean $load_mean on $(nproc) cores, from the samples"
    echo "daemon summary: $summary"
} >"$out/result.txt"
cat "$out/result.txt"
[ "$verdict" = PASS ]
}

only_result=0
if [ "${1:-}" = --result ]; then
    only_result=1
    shift
fi
build=${1:?usage: tools/soak.sh BUILD_DIR [SECONDS] [OUT_DIR]}
seconds=${2:-3600}
out=${3:-$build/soak}
here=$(cd "$(dirname "$0")/.." && pwd)
rss_tolerance_kb=${VSET_SOAK_RSS_TOLERANCE_KB:-4096}  # 4 MiB: allocator arenas settle, leaks do not
warmup_s=60
period_s=30
if [ "$only_result" -eq 0 ]; then
    run
fi
result
