#!/usr/bin/env bash
# vsetd@.service is vsetd.service with the instance's config, runtime and state directories:
# everything else (hardening, watchdog, restart policy) must be the same in both, so that a change
# to one is made to the other. Comments, the description and the template's Conflicts= aside,
# the two must be identical once the instance's names are mapped back to the single daemon's.
#   units_agree.sh vsetd.service vsetd@.service
set -euo pipefail
single=$1
template=$2
normalise() { grep -v -E '^(#|Description=|Conflicts=)' "$1"; }
if ! diff -u <(normalise "$single") \
             <(normalise "$template" | sed -e 's|/etc/vset/%i\.toml|/etc/vset/vsetd.toml|g' \
                                           -e 's|vset/%i|vset|g'); then
  echo "$template differs from $single beyond the instance's names (diff above)"
  exit 1
fi
# And the template really is per instance: config, state and runtime directory.
for key in 'ExecStart=.*/etc/vset/%i\.toml' 'ExecStartPre=.*/etc/vset/%i\.toml' \
           'StateDirectory=vset/%i$' 'RuntimeDirectory=vset/%i$'; do
  grep -q -E "^$key" "$template" || { echo "$template has no line matching $key"; exit 1; }
done
echo "the units agree"
