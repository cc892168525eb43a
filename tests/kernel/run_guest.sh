#!/usr/bin/env bash
# The kernel tier: runs GoogleTest programs inside Debian's own kernel under qemu, against the
# kernel's virtual devices (vcan, uhid, vivid), because the build machines' kernel has none.
#
#   run_guest.sh <cache dir> <test binary> <gtest filter> [<test binary> <gtest filter> ...]
#
# Every test the filters select (as the host's `--gtest_list_tests` lists them) must report PASS
# from the guest; SKIPPED counts as a failure here, since in the guest the driver is present.
# Exit status: 0 all passed, 1 a failure (or a hung guest, killed by the timeout), 77 qemu cannot
# run on this machine (ctest's SKIP_RETURN_CODE).
#
# What it does: installs qemu-system-x86, busybox-static, cpio and kmod from Debian when missing;
# fetches the kernel image package (`apt-get download`, unpacked with `dpkg-deb -x`, not installed)
# into <cache dir>; builds v4l2loopback from Debian's v4l2loopback-dkms source (downloaded, not
# installed) against linux-headers-<version> (installed when missing); builds a busybox initramfs
# holding tests/kernel/init.sh and only the modules it loads (with their modules.dep dependencies); boots it with the host's root shared read-only
# over 9p; prints the guest's console. The kernel package, its vmlinuz, v4l2loopback.ko and the
# initramfs stay cached for reruns.
#
# Environment: VSET_KERNEL_VERSION (e.g. 6.1.0-59-amd64; default: what linux-image-amd64 depends
# on, or the cached one), VSET_GUEST_TIMEOUT (seconds, default 300).
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
if [ $# -lt 3 ] || [ $(($# % 2)) -ne 1 ]; then
  echo "usage: $0 <cache dir> <test binary> <gtest filter> [<test binary> <gtest filter> ...]" >&2
  exit 64
fi
cache=$1
shift
mkdir -p "$cache"
cache=$(cd "$cache" && pwd)
guest_timeout=${VSET_GUEST_TIMEOUT:-300}

say() { echo "kernel tier: $*"; }
skip() {
  say "SKIPPED: $*"
  exit 77
}
fail() {
  say "FAILED: $*"
  exit 1
}

# The modules init.sh loads; their dependencies come from modules.dep.
modules=(virtio_pci 9pnet_virtio 9p can-raw vcan uhid hid-generic vivid)

# --- Packages -----------------------------------------------------------------------------------
need=()
command -v qemu-system-x86_64 >/dev/null || need+=(qemu-system-x86)
# The initramfs needs the static busybox (the plain busybox package links against libc).
dpkg-query -W -f='${Status}' busybox-static 2>/dev/null | grep -q "ok installed" || need+=(busybox-static)
command -v cpio >/dev/null || need+=(cpio)
command -v depmod >/dev/null || need+=(kmod)
if ((${#need[@]})); then
  sudo=()
  if [ "$(id -u)" -ne 0 ]; then
    sudo -n true 2>/dev/null || skip "qemu cannot run here: ${need[*]} missing and no root to install them"
    sudo=(sudo -n)
  fi
  say "installing ${need[*]}"
  { "${sudo[@]}" apt-get update -qq && DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq \
    --no-install-recommends "${need[@]}" >/dev/null; } || skip "qemu cannot run here: installing ${need[*]} failed"
fi
qemu-system-x86_64 -version >/dev/null 2>&1 || skip "qemu-system-x86_64 does not start on this machine"

# --- Kernel image ------------------------------------------------------------------------------
version=${VSET_KERNEL_VERSION:-}
if [ -z "$version" ] && [ -f "$cache/version" ]; then
  version=$(cat "$cache/version")
fi
if [ -z "$version" ]; then
  version=$(apt-cache depends linux-image-amd64 2>/dev/null | awk '$1 == "Depends:" && $2 ~ /^linux-image-[0-9]/ {
    sub(/^linux-image-/, "", $2); print $2; exit }')
  [ -n "$version" ] || fail "cannot resolve the kernel version from linux-image-amd64 (apt-get update?); set VSET_KERNEL_VERSION"
fi
# Cached: the package (about 70 MB) and its vmlinuz. The unpacked modules (about 400 MB) live only
# while an initramfs is built.
deb=$(find "$cache" -maxdepth 1 -name "linux-image-${version}_*.deb" | head -1)
if [ -z "$deb" ]; then
  say "fetching linux-image-$version"
  rm -f "$cache"/linux-image-*.deb "$cache"/vmlinuz-* "$cache"/initrd-*
  (cd "$cache" && apt-get download -q "linux-image-$version" >/dev/null 2>&1) ||
    fail "apt-get download linux-image-$version failed"
  deb=$(find "$cache" -maxdepth 1 -name "linux-image-${version}_*.deb" | head -1)
fi
echo "$version" >"$cache/version"
vmlinuz=$cache/vmlinuz-$version

# --- v4l2loopback, built from Debian's source against the same kernel's headers ----------------
headers=/usr/src/linux-headers-$version
if [ ! -f "$headers/Makefile" ]; then
  sudo=()
  if [ "$(id -u)" -ne 0 ]; then
    sudo -n true 2>/dev/null || fail "linux-headers-$version is missing and there is no root to install it"
    sudo=(sudo -n)
  fi
  say "installing linux-headers-$version"
  DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq --no-install-recommends \
    "linux-headers-$version" >/dev/null || fail "installing linux-headers-$version failed"
fi
loopback=$cache/v4l2loopback-$version.ko
if [ ! -f "$loopback" ]; then
  say "building v4l2loopback for $version"
  src=$cache/v4l2loopback-src
  rm -rf "$src" "$cache"/v4l2loopback-dkms_*.deb
  (cd "$cache" && apt-get download -q v4l2loopback-dkms >/dev/null 2>&1) || fail "apt-get download v4l2loopback-dkms failed"
  mkdir -p "$src"
  dpkg-deb -x "$cache"/v4l2loopback-dkms_*.deb "$src/deb"
  cp -r "$src"/deb/usr/src/v4l2loopback-*/. "$src/"
  make -s -C "$headers" M="$src" modules >"$src/build.log" 2>&1 || {
    cat "$src/build.log"
    fail "building v4l2loopback against $headers failed"
  }
  cp "$src/v4l2loopback.ko" "$loopback"
  rm -rf "$src" "$cache"/v4l2loopback-dkms_*.deb
fi

# --- Initramfs: busybox, init.sh, the modules; rebuilt only when init.sh or this script change --
initrd=$cache/initrd-$version.cpio.gz
stamp=$(cat "$here/init.sh" "$0" "$loopback" | sha256sum | cut -c1-16)
if [ ! -f "$initrd" ] || [ ! -f "$vmlinuz" ] || [ "$(cat "$initrd.stamp" 2>/dev/null)" != "$stamp" ]; then
  root=$cache/unpacked
  stage=$cache/initramfs
  rm -rf "$root" "$stage"
  dpkg-deb -x "$deb" "$root"
  depmod -b "$root" "$version"
  cp "$root/boot/vmlinuz-$version" "$vmlinuz"
  mkdir -p "$stage"/{bin,dev,proc,sys,host,lib/modules/"$version"}
  cp /bin/busybox "$stage/bin/busybox"
  ln -s busybox "$stage/bin/sh"
  install -m 755 "$here/init.sh" "$stage/init"
  mods=$root/lib/modules/$version
  cp "$mods"/modules.builtin* "$mods"/modules.order "$stage/lib/modules/$version/"
  for m in "${modules[@]}"; do
    # modules.dep names files with '-' or '_' as built; modprobe treats them alike.
    pattern=${m//[-_]/[-_]}
    line=$(grep -E "(^|/)${pattern}\.ko(\.[a-z]+)?:" "$mods/modules.dep" | head -1)
    [ -n "$line" ] || fail "module $m is not in linux-image-$version"
    for f in ${line//:/}; do
      mkdir -p "$stage/lib/modules/$version/$(dirname "$f")"
      cp "$mods/$f" "$stage/lib/modules/$version/$f"
    done
  done
  mkdir -p "$stage/lib/modules/$version/extra"
  cp "$loopback" "$stage/lib/modules/$version/extra/v4l2loopback.ko"
  depmod -b "$stage" "$version"
  (cd "$stage" && find . | cpio -o -H newc --quiet | gzip -1) >"$initrd"
  echo "$stamp" >"$initrd.stamp"
  rm -rf "$root" "$stage"
fi

# --- The tests: what the guest runs, and what must come back PASS -------------------------------
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
: >"$work/expected"
mkdir -p "$work/extra"
while [ $# -gt 0 ]; do
  bin=$(readlink -f "$1")
  filter=$2
  shift 2
  [ -x "$bin" ] || fail "$bin is not built"
  # Listed on the host: listing needs no kernel support.
  before=$(wc -l <"$work/expected")
  "$bin" --gtest_list_tests "--gtest_filter=$filter" | awk '
    /^[^ ]/ { suite = $1 }
    /^  / { print suite $1 }' >>"$work/expected"
  [ "$(wc -l <"$work/expected")" -gt "$before" ] || fail "no test in $bin matches $filter"
  echo "$(dirname "$bin") $bin $filter" >>"$work/extra/tests.list"
done
# A second archive appended to the cached one: the kernel unpacks both.
(cd "$work/extra" && echo tests.list | cpio -o -H newc --quiet | gzip -1) | cat "$initrd" - >"$work/initrd.gz"

# --- Boot ----------------------------------------------------------------------------------------
accel=(-accel tcg -cpu max)
if [ -w /dev/kvm ]; then
  accel=(-accel kvm -cpu host)
fi
say "booting linux $version ($(wc -l <"$work/expected") tests, timeout ${guest_timeout}s)"
start=$(date +%s)
set +eo pipefail
timeout -k 10 "$guest_timeout" qemu-system-x86_64 "${accel[@]}" -m 1024 -smp 2 -nodefaults -display none \
  -no-reboot -serial stdio -kernel "$vmlinuz" -initrd "$work/initrd.gz" \
  -append "console=ttyS0 quiet loglevel=3 panic=-1" \
  -virtfs local,path=/,mount_tag=host,security_model=none,readonly=on,multidevs=remap \
  </dev/null 2>&1 | tr -d '\r' | tee "$work/console"
status=${PIPESTATUS[0]}
set -eo pipefail
elapsed=$(($(date +%s) - start))

# --- Verdicts ------------------------------------------------------------------------------------
echo
say "guest ran ${elapsed}s"
failed=0
while read -r name; do
  verdict=$(awk -v n="$name" '$1 == "VSET-KTEST" && $3 == n && $2 ~ /^(PASS|FAIL|SKIP|CRASH)$/ { print $2; exit }' \
    "$work/console")
  case "$verdict" in
    PASS) say "PASS $name" ;;
    SKIP) say "FAIL $name (skipped in the guest, where its driver is present)"; failed=1 ;;
    "") say "FAIL $name (no verdict from the guest)"; failed=1 ;;
    *) say "FAIL $name ($verdict)"; failed=1 ;;
  esac
done <"$work/expected"
grep '^VSET-KTEST SETUP-FAILED' "$work/console" | sed 's/^VSET-KTEST /kernel tier: /' && failed=1
if ! grep -q '^VSET-KTEST DONE' "$work/console"; then
  if [ "$status" -eq 124 ] || [ "$status" -eq 137 ]; then
    say "the guest hung: killed after ${guest_timeout}s"
  else
    say "the guest did not finish (qemu exit status $status)"
  fi
  failed=1
fi
[ "$failed" -eq 0 ] || fail "see the guest's console above"
say "all $(wc -l <"$work/expected") guest tests passed"
