#!/usr/bin/env bash
# Static analysis of atracer's own code (src, apps, python, tests, bench, fuzz):
# clang-tidy with the repository's .clang-tidy (warnings are errors) and
# cppcheck (warning, performance and portability checks). Exits non-zero on
# any finding. Needs only a configure (preset lint), not a build.
# usage: scripts/lint.sh [FILE_REGEX]   (default: every project source file)
set -euo pipefail
cd "$(dirname "$0")/.."
cmake --preset lint > /dev/null
root=$(pwd)
all=${1:-"^$root/(src|apps|python|tests|bench|fuzz)/.*\\.cpp\$"}
status=0
# Every .clang-tidy check on the library, the CLI and the fuzzers; the same
# but the path-sensitive clang-analyzer (3.5x the time) on tests and benches
# (tests/.clang-tidy, bench/.clang-tidy). One run over every file, so no core
# waits at the end of one part for the next to start.
# The analyzer keeps its deep mode (full inlining across calls) but stops a
# top-level function's path search at 75,000 nodes, shallow mode's budget, not
# deep mode's 225,000: the functions that reach the budget took most of its
# time (catalog.cpp 9.0 -> 4.5 s, bvh.cpp 8.2 -> 3.9 s; the lint step 587 ->
# 487 s on 2 cores), and the paths past it are the longest ones.
analyzer=(-extra-arg=-Xclang -extra-arg=-analyzer-config -extra-arg=-Xclang -extra-arg=max-nodes=75000)
echo "lint: clang-tidy"
if ! run-clang-tidy-14 -p build/lint -quiet -j "$(nproc)" "${analyzer[@]}" "$all" > build/lint/clang-tidy.log 2>&1; then
  sed "s/\x1b\[[0-9;]*m//g" build/lint/clang-tidy.log | grep -E "(warning|error):" | sort -u || tail -50 build/lint/clang-tidy.log
  echo "lint: clang-tidy found problems (full log: build/lint/clang-tidy.log)"
  status=1
fi
echo "lint: cppcheck"
# Generated sources (build/) and system headers are not ours.
if ! cppcheck --project=build/lint/compile_commands.json --library=googletest --library=posix \
    --enable=warning,performance,portability --inline-suppr --error-exitcode=1 --quiet \
    -i "$root/build" --suppress='*:/usr/*' -j "$(nproc)"; then
  echo "lint: cppcheck found problems"
  status=1
fi
[ $status -eq 0 ] && echo "lint: clean"
exit $status
