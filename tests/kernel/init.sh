#!/bin/busybox sh
# /init of the kernel tier's guest (tests/kernel/run_guest.sh packs it into the initramfs).
#
# Mounts the host's root read-only over 9p at /host (cache=loose: nothing changes under a test
# run, and page-cached libraries load much faster under software emulation), loads the kernel's
# virtual devices (vcan, uhid, vivid) and v4l2loopback, runs each line of /tests.list
# ("<directory> <binary> <gtest filter>") chrooted into /host, and reports on the serial console, one line per test:
#   VSET-KTEST BOOTED <kernel release> <guest uptime>
#   VSET-KTEST SETUP-FAILED <what>             a device could not be set up
#   VSET-KTEST <PASS|FAIL|SKIP|CRASH> <Suite.Test>   CRASH: started, never finished
#   VSET-KTEST EXIT <binary> <exit status> <guest uptime>
#   VSET-KTEST DONE
# Then powers off. The host judges the verdicts; this script only reports them.
/bin/busybox --install -s /bin
export PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev

say() { echo "VSET-KTEST $*"; }
setup() {
  "$@" >/dev/null 2>&1 || { say SETUP-FAILED "$*"; "$@"; }
}

setup modprobe virtio_pci
setup modprobe 9pnet_virtio
setup modprobe 9p
mkdir -p /host
setup mount -t 9p -o trans=virtio,version=9p2000.L,ro,cache=loose,msize=524288 host /host
mount -t proc proc /host/proc
mount -t sysfs sys /host/sys
mount -t devtmpfs dev /host/dev
mkdir -p /host/dev/pts /host/dev/shm
mount -t devpts devpts /host/dev/pts
mount -t tmpfs shm /host/dev/shm
# A writable /tmp for the tests. A checkout under the host's /tmp (CI's clean clone may be one)
# would vanish under it, so the host's /tmp stays reachable at /hosttmp and each test folder's
# top directory under /tmp is bound back into the tmpfs (read-only, like the rest of the host).
mkdir -p /hosttmp
mount -o bind /host/tmp /hosttmp
mount -t tmpfs tmp /host/tmp
while read -r dir bin filter; do
  case "$dir" in
    /tmp/?*)
      top=${dir#/tmp/}
      top=${top%%/*}
      if [ ! -d "/host/tmp/$top" ]; then
        mkdir -p "/host/tmp/$top"
        setup mount -o bind "/hosttmp/$top" "/host/tmp/$top"
      fi
      ;;
  esac
done </tests.list
mount -t tmpfs run /host/run
ip link set lo up

# SocketCAN: a virtual bus, as the tests expect it (vcan0).
setup modprobe can-raw
setup modprobe vcan
setup ip link add dev vcan0 type vcan
setup ip link set vcan0 up
# HID: /dev/uhid, and hid-generic so a uhid device gets a /dev/hidraw node.
setup modprobe uhid
setup modprobe hid-generic
# V4L2: one vivid instance with a capture (/dev/video0) and an output (/dev/video1) node.
setup modprobe vivid n_devs=1 node_types=0x101
# v4l2loopback (built by run_guest.sh) as browsers need it: /dev/video9.
setup modprobe v4l2loopback devices=1 video_nr=9 exclusive_caps=1 card_label=vset

uptime_s() { cut -d' ' -f1 /proc/uptime; }
say BOOTED "$(uname -r)" "$(uptime_s)s"
while read -r dir bin filter; do
  [ -n "$bin" ] || continue
  # gtest's own lines go to the console too, so a failing test's output is in the log.
  { chroot /host /bin/sh -c "cd '$dir' && HOME=/tmp exec '$bin' --gtest_color=no '--gtest_filter=$filter'" </dev/null
    echo "VSET-KTEST EXIT $bin $? $(uptime_s)s"; } 2>&1 |
    awk '
      { print; fflush() }
      { name = $4; sub(/,$/, "", name) }  # parameterised tests: "Suite.Test/0, where ..."
      /^\[ RUN      \] / { running = name }
      /^\[       OK \] / && name == running { print "VSET-KTEST PASS " running; running = "" }
      /^\[  FAILED  \] / && name == running { print "VSET-KTEST FAIL " running; running = "" }
      /^\[  SKIPPED \] / && name == running { print "VSET-KTEST SKIP " running; running = "" }
      /^VSET-KTEST EXIT / && running != "" { print "VSET-KTEST CRASH " running; running = "" }'
done </tests.list
say DONE
sync
poweroff -f
