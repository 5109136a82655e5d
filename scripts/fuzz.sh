#!/usr/bin/env bash
# Runs each libFuzzer target for SECONDS (default 60) on its corpus: the seeds
# in fuzz/corpus/NAME, the documented malformed files in tests/bad-inputs and,
# when ../shared/scenes is there, the start of a few real files. New inputs go
# to BUILD/corpus/NAME, crashes to BUILD/crashes/, logs to BUILD/fuzz-NAME.log.
# usage: scripts/fuzz.sh [--build-dir DIR] [--jobs N] [SECONDS] [TARGET ...]
#   targets: obj ply aff catalog rays report structure gltf (default: all)
#   --build-dir DIR  use fuzzers already built there (CI: build/ci-asan);
#                    default: configure and build preset fuzz into build/fuzz
#   --jobs N         run N targets at once (default 1); where N does not
#                    divide the targets, some run in two parts (below)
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
[ ${#targets[@]} -gt 0 ] || targets=(obj ply aff catalog rays report structure gltf)
if [ -z "$build" ]; then
  build=build/fuzz
  cmake --preset fuzz > /dev/null
  cmake --build --preset fuzz
fi
shared=../shared/scenes
mkdir -p "$build/crashes"

run_target() {  # TARGET [SECONDS [PART]]: PART 2 is the rest of a target cut in two (below)
  local t=$1 secs=${2:-$seconds} part=${3:-1} work=$build/corpus/$1 log=$build/fuzz-$1.log
  [ "$part" -gt 1 ] && log=$build/fuzz-$1.part$part.log
  mkdir -p "$work"
  case $t in
    obj) cp tests/bad-inputs/obj-*.obj "$work/";;
    ply) cp tests/bad-inputs/ply-*.ply "$work/";;
    aff) cp tests/bad-inputs/aff-*.aff "$work/";;
    catalog) cp tests/bad-inputs/catalog-*.json "$work/";;
    rays) cp tests/bad-inputs/rays-*.rays* "$work/";;
    report) cp tests/bad-inputs/report-*.json "$work/" 2>/dev/null || true;;
    gltf) cp tests/bad-inputs/gltf-*.gltf tests/bad-inputs/gltf-*.glb "$work/";;
  esac
  if [ -d "$shared" ]; then
    case $t in
      obj) head -c 20000 "$shared/wooddoll/wooddoll_00.obj" > "$work/wooddoll-head.obj"; head -c 20000 "$shared/hand/hand_00.obj" > "$work/hand-head.obj";;
      ply) head -c 30000 "$shared/horse-cyberware/horse.ply" > "$work/horse-head.ply";;
      gltf) cp "$shared"/gltf/*.gltf "$work/";;
      aff) for f in car_wheel.aff floor.aff kitchen.aff; do head -c 30000 "$shared/bart-kitchen/aff/$f" > "$work/$f"; done;;
    esac
  fi
  # fuzz_structure writes a valid file and body per structure (the current format) as seeds.
  if ATRACER_FUZZ_SEEDS_DIR="$work" ASAN_OPTIONS=detect_leaks=1 "$build/fuzz/fuzz_$t" -max_total_time="$secs" -max_len=65536 -rss_limit_mb=2048 \
      -seed="$(( ${FUZZ_SEED:-1} + part - 1 ))" -timeout=10 -artifact_prefix="$build/crashes/$t-" -print_final_stats=1 "$work" "fuzz/corpus/$t" > "$log" 2>&1; then
    echo "fuzz: $t ran ${secs}s$([ "$part" -gt 1 ] && echo " (its part $part)"): $(grep -E '^stat::number_of_executed_units' "$log" | awk '{print $2}') inputs, no problem"
  else
    echo "fuzz: $t FOUND A PROBLEM (see $log and $build/crashes/)"
    grep -E "SUMMARY|ERROR" "$log" | head -5 || true
    return 1
  fi
}

# The targets laid end to end in time and cut into `jobs` lanes of equal
# length (McNaughton's wrap-around rule), each lane run on its own core. A
# target cut at the end of a lane runs its first part there and the rest at
# the start of the next lane, on the same corpus; the two parts never run at
# once, since no target is longer than a lane (at most one lane per target).
# Every target still gets SECONDS, and where the jobs do not divide the
# targets no core idles through a last wave of one target (7 targets at 2 at
# a time: 210 s, not 240). With one job: every target in turn.
n=${#targets[@]}
[ "$jobs" -gt "$n" ] && jobs=$n
[ "$jobs" -lt 1 ] && jobs=1
total=$((n * seconds))
lane_end() { echo $(( ($1 + 1) * total / jobs )); }
lanes=()
pos=0 lane=0
for t in "${targets[@]}"; do
  left=$seconds part=1
  while [ $left -gt 0 ]; do
    while [ $pos -ge "$(lane_end $lane)" ]; do lane=$((lane + 1)); done
    room=$(( $(lane_end $lane) - pos ))
    take=$(( left < room ? left : room ))
    lanes[lane]="${lanes[lane]:-} $t:$take:$part"
    pos=$((pos + take)) left=$((left - take)) part=$((part + 1))
  done
done
failed=0
pids=()
for l in "${lanes[@]}"; do
  (
    ok=0
    for piece in $l; do
      IFS=: read -r t secs part <<< "$piece"
      run_target "$t" "$secs" "$part" || ok=1
    done
    exit $ok
  ) &
  pids+=($!)
done
for p in "${pids[@]}"; do wait "$p" || failed=1; done
exit $failed
