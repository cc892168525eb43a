#!/bin/sh
# One decoder regression (tests/decode/README.md): runs vset-decode on a checked-in capture, from
# the file and again through a pipe in small writes (so messages straddle reads), and diffs both
# outputs against the checked-in expectation.
#   run_decode_test.sh VSET_DECODE PROTOCOL FORMAT CAPTURE EXPECTED [EXIT_STATUS [OPTION...]]
# EXIT_STATUS defaults to 0; OPTIONs (--profile P, --config FILE) go to vset-decode as they are.
set -u
if [ $# -lt 5 ]; then
    echo "usage: $0 VSET_DECODE PROTOCOL FORMAT CAPTURE EXPECTED [EXIT_STATUS [OPTION...]]" >&2
    exit 2
fi
tool=$1 protocol=$2 format=$3 capture=$4 expected=$5 want=${6:-0}
shift 5
[ $# -gt 0 ] && shift
out=$(mktemp -d) || exit 1
trap 'rm -rf "$out"' EXIT

"$tool" --protocol "$protocol" --format "$format" "$@" --input "$capture" >"$out/file.jsonl" 2>"$out/file.err"
got=$?
status=0
if [ "$got" -ne "$want" ]; then
    echo "FAIL: vset-decode --input $capture exited $got, expected $want; its stderr:" >&2
    cat "$out/file.err" >&2
    status=1
fi
diff -u "$expected" "$out/file.jsonl" || status=1

# The same bytes through standard input, 7 bytes per write (a live serial link delivers them so).
dd if="$capture" bs=7 status=none |
    "$tool" --protocol "$protocol" --format "$format" "$@" --input - >"$out/pipe.jsonl" 2>"$out/pipe.err"
got=$?  # a pipeline's status is its last command's
if [ "$got" -ne "$want" ]; then
    echo "FAIL: vset-decode --input - (piped) exited $got, expected $want; its stderr:" >&2
    cat "$out/pipe.err" >&2
    status=1
fi
diff -u --label "$expected" --label "piped output" "$expected" "$out/pipe.jsonl" || status=1
exit $status
