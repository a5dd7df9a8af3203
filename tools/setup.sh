#!/usr/bin/env bash
# Install everything mkrobot needs on a fresh Debian machine: the Cortex-M4F toolchain (with
# newlib's C++ library, for the bench's peers on the M4F), QEMU, valgrind, CMake, cppcheck,
# Eigen, ffmpeg, strace and clang (apt, when run as root), a virtual environment .venv, and the
# package with its test tools (pytest, hypothesis, build, wheel, pdoc, pyarrow, dask, scipy)
# and bench extras (the bench peers: wrenfold, SymForce).
set -euo pipefail
cd "$(dirname "$0")/.."
apt_packages=(gcc g++ gcc-arm-none-eabi libnewlib-arm-none-eabi libstdc++-arm-none-eabi-newlib
              qemu-system-arm valgrind make cmake cppcheck libeigen3-dev ffmpeg strace
              clang)
missing=()
for pkg in "${apt_packages[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ "${#missing[@]}" -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "setup: installing ${missing[*]}" >&2
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
  else
    echo "setup: not root, skipping apt packages: ${missing[*]} (their tests will skip)" >&2
  fi
fi
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip >/dev/null 2>&1 || true
.venv/bin/python -m pip install -q -e '.[test,bench]'
echo "setup: done (.venv)" >&2
