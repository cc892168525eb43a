#!/usr/bin/env bash
# Checks systemd/vsetd.service without booting it: `systemd-analyze verify` (syntax, directives,
# the ExecStart binary) and `systemd-analyze security --offline` (the exposure score must stay in
# the "OK" band). The unit's /usr/bin/vsetd is pointed at the freshly built binary.
set -euo pipefail
unit=$1
binary=$2
if ! command -v systemd-analyze >/dev/null; then
  echo "systemd-analyze not installed: skipping"
  exit 77
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
sed "s|/usr/bin/vsetd|$binary|g" "$unit" > "$work/vsetd.service"
systemd-analyze verify "$work/vsetd.service"
score_line=$(systemd-analyze security --offline=true "$work/vsetd.service" | grep 'Overall exposure level')
echo "$score_line"
score=$(echo "$score_line" | sed -E 's/.*: ([0-9.]+) .*/\1/')
# systemd's bands: <= 1.9 SAFE, <= 4.9 OK, then MEDIUM, EXPOSED, UNSAFE.
awk -v s="$score" 'BEGIN { exit !(s <= 4.9) }' || { echo "exposure $score is above the OK band"; exit 1; }
