#!/usr/bin/env bash
# Installs every Debian 12 package that atracer's build and tests need.
# Idempotent: re-running installs nothing new. Needs root (or sudo) and apt.
set -euo pipefail
packages=(
  build-essential cmake g++ clang libclang-rt-14-dev clang-tidy cppcheck
  libtinyobjloader-dev libtinygltf-dev libstb-dev nlohmann-json3-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  libembree-dev libtbb-dev libxxhash-dev libopenmpi-dev openmpi-bin
  pybind11-dev python3-dev python3-numpy python3-pytest
  libsdl2-dev xvfb xauth libtinyexr-dev
  chromium
)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all ${#packages[@]} packages already installed"
  exit 0
fi
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
echo "setup: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -q
$SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
