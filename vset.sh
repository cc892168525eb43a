#!/usr/bin/env bash
# The two commands of README.md:
#   ./vset.sh demo   install what is missing, build, run the simulated studio for 5 s into build/demo.y4m
#   ./vset.sh test   install what is missing, build, run the whole test suite
set -euo pipefail
cd "$(dirname "$0")"

# Debian 12 packages the build and the tests need (README.md says why each is there).
packages=(
  g++ cmake ninja-build pkg-config
  libopencv-dev libglm-dev libtomlplusplus-dev libboost-dev libsystemd-dev
  libgtest-dev libgmock-dev libbenchmark-dev nlohmann-json3-dev
  libmodbus-dev libhidapi-dev libeigen3-dev libembree-dev libtinygltf-dev libcpp-httplib-dev
  python3-prometheus-client chromium
  ffmpeg can-utils mbpoll
  lintian dpkg-dev man-db
  qemu-system-x86 busybox-static cpio kmod linux-headers-amd64
  clang libclang-rt-14-dev
)

install_missing() {
  local missing=()
  for p in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if ((${#missing[@]})); then
    echo "vset: installing ${missing[*]}"
    local sudo=()
    if [ "$(id -u)" -ne 0 ]; then sudo=(sudo); fi
    "${sudo[@]}" apt-get update -qq
    DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  fi
}

build() {
  cmake --preset release >/dev/null
  cmake --build --preset release -j "$(nproc)"
}

case "${1:-}" in
  demo)
    install_missing
    build
    out=build/demo.y4m
    build/release/daemon/vsetd --duration "${2:-5}" --output "$out"
    # Proof that the file plays: ffmpeg decodes every frame of it.
    frames=$(ffprobe -v error -count_frames -select_streams v:0 -show_entries stream=nb_read_frames,width,height,field_order \
      -of default=nw=1 "$out" | tr '\n' ' ')
    echo "vset: $out decodes with ffmpeg: $frames"
    echo "vset: watch it with: ffplay $out   (or convert: ffmpeg -i $out demo.mp4)"
    ;;
  test)
    install_missing
    build
    ctest --preset release -j "$(nproc)"
    ;;
  *)
    echo "usage: $0 demo [seconds] | test" >&2
    exit 64
    ;;
esac
