#!/usr/bin/env bash
# Static analysis of atracer's own code (src, apps, tests, bench, fuzz):
# clang-tidy with the repository's .clang-tidy (warnings are errors) and
# cppcheck (warning, performance and portability checks). Exits non-zero on
# any finding. Needs only a configure (preset lint), not a build.
# usage: scripts/lint.sh [FILE_REGEX]   (default: every project source file)
set -euo pipefail
cd "$(dirname "$0")/.."
cmake --preset lint > /dev/null
root=$(pwd)
regex=${1:-"^$root/(src|apps|tests|bench|fuzz)/.*\\.cpp\$"}
status=0
echo "lint: clang-tidy"
if ! run-clang-tidy-14 -p build/lint -quiet -j "$(nproc)" "$regex" > build/lint/clang-tidy.log 2>&1; then
  grep -E "(warning|error):" build/lint/clang-tidy.log | sort -u || tail -50 build/lint/clang-tidy.log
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
