#!/usr/bin/env bash
# Command 2 of the README: set up, build and pass the whole test suite, then
# (unless --quick) the hardening jobs CI runs:
#   1. release   the suite (preset ci: -O3, native SIMD)
#   2. lint      clang-tidy (.clang-tidy) and cppcheck on the project's code
#   3. asan      the suite under ASan+UBSan (preset ci-asan, clang), and a
#                30-second fuzz run of every libFuzzer target from that build
#   4. tsan      the suite under ThreadSanitizer (preset ci-tsan, clang)
# usage: scripts/test.sh [--quick]     (--quick: step 1 only)
# Prints each step's time; stops at the first failing step.
set -euo pipefail
cd "$(dirname "$0")/.."
quick=0
[ "${1:-}" = "--quick" ] && quick=1
bash scripts/setup.sh
step() {
  local name=$1; shift
  local t0=$SECONDS
  echo "== test.sh: $name"
  "$@"
  echo "== test.sh: $name passed in $((SECONDS - t0)) s"
}
suite() {  # PRESET
  cmake --preset "$1" > /dev/null
  cmake --build --preset "$1"
  ctest --preset "$1"
}
step release suite ci
[ $quick -eq 1 ] && exit 0
step lint bash scripts/lint.sh
step asan suite ci-asan
step fuzz-smoke bash scripts/fuzz.sh --build-dir build/ci-asan --jobs 2 30
step tsan suite ci-tsan
echo "== test.sh: all passed in $SECONDS s"
