#!/usr/bin/env bash
# Runs each libFuzzer target for SECONDS (default 60) on its corpus: the seeds
# in fuzz/corpus/NAME, the documented malformed files in tests/bad-inputs and,
# when ../shared/scenes is there, the start of a few real files. New inputs go
# to BUILD/corpus/NAME, crashes to BUILD/crashes/, logs to BUILD/fuzz-NAME.log.
# usage: scripts/fuzz.sh [--build-dir DIR] [--jobs N] [SECONDS] [TARGET ...]
#   targets: obj ply aff catalog rays report structure (default: all)
#   --build-dir DIR  use fuzzers already built there (CI: build/ci-asan);
#                    default: configure and build preset fuzz into build/fuzz
#   --jobs N         run N targets at once (default 1)
#   FUZZ_SEED=S      libFuzzer seed (default 1, so a CI failure replays the same way)
# Exits non-zero when any target finds a crash, leak, hang or UB.
set -euo pipefail
cd "$(dirname "$0")/.."
build="" jobs=1
while [ $# -gt 0 ]; do
  case $1 in
    --build-dir) build=$2; shift 2;;
    --jobs) jobs=$2; shift 2;;
    *) break;;
  esac
done
seconds=${1:-60}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(obj ply aff catalog rays report structure)
if [ -z "$build" ]; then
  build=build/fuzz
  cmake --preset fuzz > /dev/null
  cmake --build --preset fuzz
fi
shared=../shared/scenes
mkdir -p "$build/crashes"

run_target() {
  local t=$1 work=$build/corpus/$1 log=$build/fuzz-$1.log
  mkdir -p "$work"
  case $t in
    obj) cp tests/bad-inputs/obj-*.obj "$work/";;
    ply) cp tests/bad-inputs/ply-*.ply "$work/";;
    aff) cp tests/bad-inputs/aff-*.aff "$work/";;
    catalog) cp tests/bad-inputs/catalog-*.json "$work/";;
    rays) cp tests/bad-inputs/rays-*.rays* "$work/";;
    report) cp tests/bad-inputs/report-*.json "$work/" 2>/dev/null || true;;
  esac
  if [ -d "$shared" ]; then
    case $t in
      obj) head -c 20000 "$shared/wooddoll/wooddoll_00.obj" > "$work/wooddoll-head.obj"; head -c 20000 "$shared/hand/hand_00.obj" > "$work/hand-head.obj";;
      ply) head -c 30000 "$shared/horse-cyberware/horse.ply" > "$work/horse-head.ply";;
      aff) for f in car_wheel.aff floor.aff kitchen.aff; do head -c 30000 "$shared/bart-kitchen/aff/$f" > "$work/$f"; done;;
    esac
  fi
  # fuzz_structure writes a valid file and body per structure (the current format) as seeds.
  if ATRACER_FUZZ_SEEDS_DIR="$work" ASAN_OPTIONS=detect_leaks=1 "$build/fuzz/fuzz_$t" -max_total_time="$seconds" -max_len=65536 -rss_limit_mb=2048 \
      -seed="${FUZZ_SEED:-1}" -timeout=10 -artifact_prefix="$build/crashes/$t-" -print_final_stats=1 "$work" "fuzz/corpus/$t" > "$log" 2>&1; then
    echo "fuzz: $t ran ${seconds}s: $(grep -E '^stat::number_of_executed_units' "$log" | awk '{print $2}') inputs, no problem"
  else
    echo "fuzz: $t FOUND A PROBLEM (see $log and $build/crashes/)"
    grep -E "SUMMARY|ERROR" "$log" | head -5 || true
    return 1
  fi
}

failed=0
pids=()
for t in "${targets[@]}"; do
  run_target "$t" &
  pids+=($!)
  if [ ${#pids[@]} -ge "$jobs" ]; then
    wait "${pids[0]}" || failed=1
    pids=("${pids[@]:1}")
  fi
done
for p in "${pids[@]}"; do wait "$p" || failed=1; done
exit $failed
