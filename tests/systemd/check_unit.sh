#!/usr/bin/env bash
# Checks a unit of systemd/ without booting it: `systemd-analyze verify` (syntax, directives, the
# ExecStart binary, the man page Documentation= names) and `systemd-analyze security --offline`
# (the exposure score must stay in the "OK" band). The unit's /usr/bin/vsetd is pointed at the
# freshly built binary and man: pages are looked up in MANDIR (packaging/man).
#   check_unit.sh UNIT BINARY MANDIR [INSTANCE]   (INSTANCE for a template unit such as vsetd@.service)
set -euo pipefail
unit=$1
binary=$2
mandir=$3
instance=${4:-}
if ! command -v systemd-analyze >/dev/null; then
  echo "systemd-analyze not installed: skipping"
  exit 77
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
name=$(basename "$unit")
sed "s|/usr/bin/vsetd|$binary|g" "$unit" > "$work/$name"
# A template is checked through one instance of it (systemd finds the template beside it).
[ -n "$instance" ] && name=${name/@./@$instance.}
MANPATH=$mandir systemd-analyze verify "$work/$name"
score_line=$(systemd-analyze security --offline=true "$work/$name" | grep 'Overall exposure level')
echo "$score_line"
score=$(echo "$score_line" | sed -E 's/.*: ([0-9.]+) .*/\1/')
# systemd's bands: <= 1.9 SAFE, <= 4.9 OK, then MEDIUM, EXPOSED, UNSAFE.
awk -v s="$score" 'BEGIN { exit !(s <= 4.9) }' || { echo "exposure $score is above the OK band"; exit 1; }
