#!/usr/bin/env bash
# Builds the Debian package from the build tree (cpack) and checks it without installing it on
# this system: its fields and dependencies, files, conffiles and maintainer scripts; lintian; the
# man pages; and, unpacked into a throwaway root, the units (they name installed files, verify and
# keep their security score there) and the shipped config (valid for the shipped vsetd); then
# dpkg installs it into another root, again over an edited conffile, and purges it.
#   check_package.sh CPACK_CONFIG VERSION
set -euo pipefail
cpack_config=$1
version=$2
for tool in cpack dpkg-deb dpkg-shlibdeps lintian groff man systemd-analyze systemd-sysusers readelf; do
  if ! command -v "$tool" >/dev/null; then
    echo "$tool not installed (vset.sh installs it): skipping"
    exit 77
  fi
done
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
failures=0
fail() {
  echo "FAIL: $*"
  failures=$((failures + 1))
}

# --- The package -----------------------------------------------------------------------------
cpack --config "$cpack_config" -B "$work/out" > "$work/cpack.log" 2>&1 || { cat "$work/cpack.log"; exit 1; }
arch=$(dpkg --print-architecture)
deb=$work/out/vset_${version}_${arch}.deb
[ -f "$deb" ] || { cat "$work/cpack.log"; echo "FAIL: cpack made no $deb"; exit 1; }
echo "built $(basename "$deb"), $(stat -c %s "$deb") bytes"

for field in Package:vset "Version:$version" "Architecture:$arch" Section:video Priority:optional; do
  got=$(dpkg-deb --field "$deb" "${field%%:*}")
  [ "$got" = "${field#*:}" ] || fail "${field%%:*} is '$got', not '${field#*:}'"
done
depends=$(dpkg-deb --field "$deb" Depends)
echo "Depends: $depends"
dep_names=" $(echo "$depends" | tr ',' '\n' | sed -E 's/^ *([^ (]+).*/\1/' | tr '\n' ' ') "
[[ $dep_names == *" systemd "* ]] || fail "Depends lacks systemd (the units, systemd-sysusers)"

root=$work/root
dpkg-deb -x "$deb" "$root"
dpkg-deb -e "$deb" "$work/control"

# Every shared library a shipped program needs comes from a package in Depends: each NEEDED entry,
# found through the dynamic linker's cache, owned (dpkg -S, one call for all) by one of them.
# (No `producer | grep -q` in this script: with pipefail an early exit of the reader fails it.)
ldconfig -p > "$work/ldcache"
declare -A needed_by=()
for program in "$root"/usr/bin/*; do
  for soname in $(readelf -d "$program" | sed -n -E 's/.*\(NEEDED\).*\[(.*)\]/\1/p'); do
    needed_by[$soname]+=" $(basename "$program")"
  done
done
# On a merged /usr the cache may name /lib/... where the package ships /usr/lib/... (or the other
# way round): ask dpkg for both.
mapfile -t paths < <(awk -v names=" ${!needed_by[*]} " 'index(names, " " $1 " ") { print $NF }' "$work/ldcache" |
                     sed -E 'p; s|^/usr/lib/|/lib/|; t; s|^/lib/|/usr/lib/|' | sort -u)
dpkg -S "${paths[@]}" > "$work/owners" 2> /dev/null || true
failures_before=$failures
for soname in "${!needed_by[@]}"; do
  # "pkg1:amd64, pkg2:amd64: /dir/soname" -> the package names.
  owners=$(awk -v s="$soname" -F': ' '{ n = split($2, p, "/") } p[n] == s { print $1 }' "$work/owners" |
           sed -E 's/, /\n/g' | sed -E 's/:.*//' | sort -u | tr '\n' ' ')
  owners=${owners% }
  found=no
  for p in $owners; do [[ $dep_names == *" $p "* ]] && found=yes; done
  [ $found = yes ] ||
    fail "${needed_by[$soname]# } need $soname (from: ${owners:-no package}) but Depends names none of its packages"
done
((failures == failures_before)) && echo "the programs need ${#needed_by[@]} libraries, each from a package in Depends"

# --- Files -----------------------------------------------------------------------------------
expected=(
  usr/bin/vsetd usr/bin/vsetctl usr/bin/vset-sim usr/bin/vset-decode usr/bin/vset-grid
  lib/systemd/system/vsetd.service lib/systemd/system/vsetd@.service
  usr/lib/sysusers.d/vset.conf etc/vset/vsetd.toml
  usr/share/man/man8/vsetd.8.gz usr/share/man/man1/vsetctl.1.gz usr/share/man/man1/vset-sim.1.gz
  usr/share/man/man1/vset-decode.1.gz usr/share/man/man1/vset-grid.1.gz
  usr/share/doc/vset/copyright usr/share/doc/vset/changelog.gz usr/share/doc/vset/README.md
  usr/share/vset/examples/studio-sim.toml usr/share/vset/scenes/example.toml
  usr/share/vset/scenes/still/still.png
)
contents=$(dpkg-deb --contents "$deb")
for f in "${expected[@]}"; do
  grep -q -E " \./$f\$" <<< "$contents" || fail "the package has no /$f"
done
for program in "$root"/usr/bin/*; do
  [ -x "$program" ] || fail "$program is not executable"
  readelf -S "$program" > "$work/sections"
  grep -q '\.debug_info' "$work/sections" && fail "$(basename "$program") is not stripped"
done
# Nothing is owned by anyone but root in the archive.
awk '{ print $2 }' <<< "$contents" | grep -v -x 'root/root' && fail "files not owned by root/root"

# --- Conffiles and maintainer scripts --------------------------------------------------------
[ "$(cat "$work/control/conffiles")" = /etc/vset/vsetd.toml ] ||
  fail "conffiles is '$(cat "$work/control/conffiles")', not /etc/vset/vsetd.toml"
for f in $(cat "$work/control/conffiles"); do
  [ -f "$root$f" ] || fail "conffile $f is not in the package"
done
for script in postinst prerm postrm; do
  [ -x "$work/control/$script" ] || { fail "no executable $script"; continue; }
  sh -n "$work/control/$script" || fail "$script: shell syntax"
done
grep -q 'systemd-sysusers .*vset.conf' "$work/control/postinst" || fail "postinst does not create the user"

# --- lintian: no error and no warning (the info tags are printed, not failed on) ------------
lintian --info --display-info "$deb" > "$work/lintian.txt" 2>&1 || true
grep -v -e '^running with root privileges' -e '^N:' "$work/lintian.txt" | sed 's/^/lintian: /' || true
grep -q -E '^[EW]: ' "$work/lintian.txt" && fail "lintian reports errors or warnings (above)"

# --- Man pages: format without a warning, and document each program's options ---------------
for page in "$root"/usr/share/man/man*/*.gz; do
  zcat "$page" | groff -ww -z -man 2> "$work/groff.txt" || fail "$page: groff failed"
  [ -s "$work/groff.txt" ] && { cat "$work/groff.txt"; fail "$(basename "$page"): groff warnings"; }
  LC_ALL=C.UTF-8 MANWIDTH=80 man --warnings -l "$page" 2> "$work/man.txt" > /dev/null || fail "$page: man failed"
  [ -s "$work/man.txt" ] && { cat "$work/man.txt"; fail "$(basename "$page"): man warnings"; }
done
for program in "$root"/usr/bin/*; do
  name=$(basename "$program")
  page=$(ls "$root"/usr/share/man/man*/"$name".[18].gz 2> /dev/null | head -1)
  [ -n "$page" ] || { fail "$name has no man page"; continue; }
  src=$(zcat "$page" | sed 's/\\-/-/g')
  help=$("$program" --help)
  # Every option --help names is in the page ...
  for opt in $(grep -o -E -- '--[a-z][a-z0-9-]*' <<< "$help" | sort -u); do
    grep -q -- "$opt\\b" <<< "$src" || fail "$name --help has $opt, its man page does not"
  done
  # ... and every option the page's OPTIONS section defines is one the program has.
  for opt in $(awk '/^\.SH OPTIONS/ { on = 1; next } /^\.SH/ { on = 0 } on && prev == ".TP" { print } { prev = $0 }' <<< "$src" |
               grep -o -E -- '--[a-z][a-z0-9-]*' | sort -u); do
    [ "$opt" = --help ] && continue
    grep -q -- "$opt\\b" <<< "$help" || fail "$name's man page has $opt, its --help does not"
  done
done

# --- In a throwaway root: the units, the config, the maintainer scripts ----------------------
external=()  # programs the units run from the package's Depends
for unit in vsetd.service vsetd@.service; do
  instance=$unit
  [ "$unit" = vsetd@.service ] && instance=vsetd@cam1.service
  file=$root/lib/systemd/system/$unit
  while read -r exec_line; do
    cmd=${exec_line#*=}
    binary=${cmd%% *}
    [ -x "$root$binary" ] && continue
    # Not the package's (ExecReload's /bin/kill): then a package it depends on must have it.
    owner=$(dpkg -S "$binary" 2> /dev/null | head -1 | cut -d: -f1)
    if [[ -n $owner && $dep_names == *" $owner "* ]]; then
      [[ " ${external[*]} " == *" $binary "* ]] || external+=("$binary")
    else
      fail "$unit runs $binary, which neither the package nor its Depends install"
    fi
  done < <(grep -E '^Exec[A-Za-z]*=' "$file")
  grep -q '^User=vset$' "$file" || fail "$unit does not run as vset"
done
# The single daemon's config is the conffile; the instance's is named by the instance.
grep -q -E '^ExecStart=/usr/bin/vsetd --config /etc/vset/vsetd.toml$' "$root/lib/systemd/system/vsetd.service" ||
  fail "vsetd.service does not run /etc/vset/vsetd.toml"
# systemd-analyze needs the standard targets in the root; the man page comes from the package.
cp -n /lib/systemd/system/*.target "$root/lib/systemd/system/" 2> /dev/null || true
# ... and the programs they run from its Depends, as an installed system has them.
for binary in "${external[@]}"; do
  mkdir -p "$root$(dirname "$binary")" && cp -n "$binary" "$root$binary"
done
for unit in vsetd.service vsetd@cam1.service; do
  MANPATH=$root/usr/share/man systemd-analyze verify --root="$root" "$unit" || fail "$unit: systemd-analyze verify"
  score_line=$(systemd-analyze security --offline=true --root="$root" "$unit" | grep 'Overall exposure level')
  echo "$score_line"
  score=$(echo "$score_line" | sed -E 's/.*: ([0-9.]+) .*/\1/')
  awk -v s="$score" 'BEGIN { exit !(s <= 4.9) }' || fail "$unit: exposure $score is above the OK band"
done
rm -f "$root"/lib/systemd/system/*.target
for binary in "${external[@]}"; do
  rm -f "$root$binary" && rmdir --ignore-fail-on-non-empty "$root$(dirname "$binary")"
done

# The shipped binary accepts the shipped config and the examples.
for config in "$root"/etc/vset/vsetd.toml "$root"/usr/share/vset/examples/*.toml; do
  "$root/usr/bin/vsetd" --check-config "$config" > "$work/check.txt" 2>&1 || {
    cat "$work/check.txt"
    fail "the packaged vsetd rejects ${config#"$root"}"
  }
done

# dpkg installs the package into another root, running the maintainer scripts there without a
# chroot (--force-script-chrootless, which sets DPKG_ROOT): an empty database, this system's users
# and groups (video and dialout among them); the libraries are this system's (--force-depends).
inst=$work/installed
mkdir -p "$inst/etc" "$inst/var/lib/dpkg/info" "$inst/var/lib/dpkg/updates" "$inst/var/lib/dpkg/triggers"
touch "$inst/var/lib/dpkg/status" "$inst/var/lib/dpkg/available" "$inst/var/lib/dpkg/statoverride"
cp /etc/passwd /etc/group "$inst/etc/"
sed -i '/^vset:/d' "$inst/etc/passwd" "$inst/etc/group"
dpkg_in_root() {
  # No terminal: a conffile prompt would fail here rather than wait.
  dpkg --root="$inst" --force-script-chrootless --force-depends --log=/dev/null "$@" < /dev/null \
    > "$work/dpkg.txt" 2>&1 || { cat "$work/dpkg.txt"; fail "dpkg $*"; }
}
dpkg_in_root -i "$deb"
IFS=: read -r _ _ uid gid _ home shell < <(grep '^vset:' "$inst/etc/passwd") || fail "the postinst made no user vset"
echo "user vset: uid $uid gid $gid home $home shell $shell"
[ "${uid:-0}" -gt 0 ] && [ "${uid:-0}" -lt 1000 ] || fail "vset is not a system user (uid ${uid:-none})"
[ "$shell" = /usr/sbin/nologin ] || fail "vset's shell is $shell"
for group in video dialout; do
  grep -q -E "^$group:[^:]*:[0-9]+:(.*,)?vset(,|\$)" "$inst/etc/group" || fail "vset is not in group $group"
done
[ "$(stat -c '%a %u %g' "$inst/etc/vset")" = "750 0 $gid" ] ||
  fail "/etc/vset is $(stat -c '%a %u %g' "$inst/etc/vset"), not 750 root vset"
grep -q -x "root #$gid 750 /etc/vset" "$inst/var/lib/dpkg/statoverride" ||
  fail "no statoverride for /etc/vset: $(cat "$inst/var/lib/dpkg/statoverride")"
# An edited conffile is kept when the package is installed again (an upgrade, for dpkg's conffile
# logic: the package's copy did not change, the administrator's did), without a prompt; the
# postinst's second run (configure with the old version) changes nothing.
echo "# edited by the administrator" >> "$inst/etc/vset/vsetd.toml"
dpkg_in_root -i "$deb"
[ "$(tail -n 1 "$inst/etc/vset/vsetd.toml")" = "# edited by the administrator" ] || fail "the upgrade replaced the edited conffile"
[ "$(grep -c '^vset:' "$inst/etc/passwd")" = 1 ] || fail "vset is in passwd more than once"
[ "$(stat -c '%a %u %g' "$inst/etc/vset")" = "750 0 $gid" ] || fail "/etc/vset's mode changed on the upgrade"
# Purge: the statoverride, the config and the daemons' state go; the user stays.
mkdir -p "$inst/var/lib/vset/cam1"
dpkg_in_root --purge vset
[ -s "$inst/var/lib/dpkg/statoverride" ] && fail "purge left the statoverride"
[ -e "$inst/etc/vset" ] && fail "purge left /etc/vset"
[ -e "$inst/var/lib/vset" ] && fail "purge left /var/lib/vset"
[ -e "$inst/usr/bin/vsetd" ] && fail "purge left /usr/bin/vsetd"

if ((failures)); then
  echo "$failures check(s) failed"
  exit 1
fi
echo "the package is complete"
