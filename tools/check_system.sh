#!/usr/bin/env bash
# System prerequisites: Python 3.11 (the ROS wheels are cp311), CMake, a C/C++ compiler, and Mesa EGL for headless rendering.
set -euo pipefail
python=${1:-python3}
"$python" -c 'import sys; assert sys.version_info[:2] == (3, 11), f"Python 3.11 is required (ros-jazzy wheels are cp311), found {sys.version.split()[0]}"'
missing=()
command -v cmake >/dev/null || missing+=(cmake)
command -v c++ >/dev/null || missing+=(g++)
ldconfig -p | grep -q 'libEGL_mesa.so' || missing+=(libegl-mesa0 libegl1 libgl1-mesa-dri)
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends "${missing[@]}"
  else
    echo "missing system packages: ${missing[*]} (install them with your package manager, or run make setup as root on Debian)" >&2
    exit 1
  fi
fi
