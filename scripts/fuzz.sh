#!/usr/bin/env bash
# Builds the libFuzzer targets (preset fuzz: clang, ASan+UBSan) and runs each
# for SECONDS (default 60) on its corpus: the seeds in fuzz/corpus/NAME plus,
# when ../shared/scenes is there, the start of a few real files. New inputs go
# to build/fuzz/corpus/NAME; crashes to build/fuzz/crashes/.
# usage: scripts/fuzz.sh [SECONDS] [TARGET ...]   (targets: obj ply aff catalog rays)
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-60}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(obj ply aff catalog rays)
cmake --preset fuzz > /dev/null
cmake --build --preset fuzz
shared=../shared/scenes
mkdir -p build/fuzz/crashes
for t in "${targets[@]}"; do
  work=build/fuzz/corpus/$t
  mkdir -p "$work"
  # The documented malformed files (docs/bad-inputs.md) are seeds too.
  case $t in
    obj) cp tests/bad-inputs/obj-*.obj "$work/";;
    ply) cp tests/bad-inputs/ply-*.ply "$work/";;
    aff) cp tests/bad-inputs/aff-*.aff "$work/";;
    catalog) cp tests/bad-inputs/catalog-*.json "$work/";;
    rays) cp tests/bad-inputs/rays-*.rays* "$work/";;
  esac
  if [ -d "$shared" ]; then
    case $t in
      obj) head -c 20000 "$shared/wooddoll/wooddoll_00.obj" > "$work/wooddoll-head.obj"; head -c 20000 "$shared/hand/hand_00.obj" > "$work/hand-head.obj";;
      ply) head -c 30000 "$shared/horse-cyberware/horse.ply" > "$work/horse-head.ply";;
      aff) for f in car_wheel.aff floor.aff kitchen.aff; do head -c 30000 "$shared/bart-kitchen/aff/$f" > "$work/$f"; done;;
    esac
  fi
  echo "fuzz: $t for ${seconds}s"
  if ! ASAN_OPTIONS=detect_leaks=1 ./build/fuzz/fuzz/fuzz_$t -max_total_time="$seconds" -max_len=65536 -rss_limit_mb=2048 \
      -timeout=10 -artifact_prefix=build/fuzz/crashes/$t- -print_final_stats=1 "$work" "fuzz/corpus/$t" > "build/fuzz/$t.log" 2>&1; then
    echo "fuzz: $t FOUND A PROBLEM (see build/fuzz/$t.log and build/fuzz/crashes/)"
    failed=1
  fi
  grep -E "stat::number_of_executed_units|SUMMARY" "build/fuzz/$t.log" || true
done
exit ${failed:-0}
