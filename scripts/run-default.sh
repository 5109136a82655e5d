#!/usr/bin/env bash
# Command 1 of the README: set up, build (release), and render the built-in
# default scene (an animation) to PNG frames plus a stats file.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cmake --preset release
cmake --build --preset release --target atracer
out=${1:-out/default}
./build/release/atracer -save --out "$out" -statsFile "$out/stats.csv" -th "$(nproc)"
echo "frames and stats written to $out/"
