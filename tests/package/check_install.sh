#!/bin/sh
# The installed package, as a user meets it (ctest: Package.InstallBuildAndRunTheExample):
# installs BUILD into a fresh prefix, builds examples/raycast against it with
# find_package(atracer), runs it, and imports the installed Python module.
# usage: check_install.sh SOURCE_DIR BUILD_DIR WORK_DIR [PYTHON]
set -eu
src=$1 build=$2 work=$3 python=${4:-}
rm -rf "$work"
mkdir -p "$work"
cmake --install "$build" --prefix "$work/prefix" > "$work/install.log"
for f in include/atracer/atracer.h include/atracer/version.h lib/cmake/atracer/atracerConfig.cmake \
         lib/cmake/atracer/atracerConfigVersion.cmake bin/atracer; do
  test -e "$work/prefix/$f" || { echo "missing from the install: $f"; exit 1; }
done
ls "$work/prefix"/lib*/libatracer.so* > /dev/null
cmake -S "$src/examples/raycast" -B "$work/raycast" -DCMAKE_PREFIX_PATH="$work/prefix" > "$work/configure.log"
cmake --build "$work/raycast" > "$work/build.log"
# The example runs with TMPDIR a private sticky, world-writable folder (like
# /tmp) in which "another user" planted links under the names an example could
# pick, pointing at a file that must survive; as root the links are given to
# nobody (65534), as the attacker's would be.
mkdir -p "$work/sticky"
chmod 1777 "$work/sticky"
printf 'precious\n' > "$work/precious"
for name in raycast-example.ats structure.ats; do
  ln -s "$work/precious" "$work/sticky/$name"
  [ "$(id -u)" = 0 ] && chown -h 65534:65534 "$work/sticky/$name"
done
TMPDIR="$work/sticky" "$work/raycast/raycast" marbles sbvh
TMPDIR="$work/sticky" "$work/raycast/raycast" marbles kdtree
[ "$(cat "$work/precious")" = precious ] || { echo "the example wrote through a planted link"; exit 1; }
for name in raycast-example.ats structure.ats; do
  test -L "$work/sticky/$name" || { echo "the example removed the planted link $name"; exit 1; }
done
test -z "$(find "$work/sticky" -mindepth 1 ! -type l)" || { echo "the example left files in TMPDIR"; exit 1; }
# Every installed header compiles cleanly under strict warnings with both compilers.
for h in $(cd "$work/prefix/include" && find atracer -name '*.h' | sort); do
  printf '#include <%s>\n' "$h"
done > "$work/all_headers.cpp"
for cxx in g++ clang++; do
  command -v $cxx > /dev/null || { echo "missing compiler $cxx"; exit 1; }
  $cxx -std=c++20 -fsyntax-only -Wall -Wextra -Wconversion -Wsign-conversion -Wshadow -Werror \
      -I"$work/prefix/include" "$work/all_headers.cpp" || { echo "installed headers warn under $cxx"; exit 1; }
done
# A version the package cannot satisfy is refused.
mkdir -p "$work/too-new"
printf 'cmake_minimum_required(VERSION 3.20)\nproject(p LANGUAGES CXX)\nfind_package(atracer 9.0 CONFIG REQUIRED)\n' > "$work/too-new/CMakeLists.txt"
if cmake -S "$work/too-new" -B "$work/too-new/build" -DCMAKE_PREFIX_PATH="$work/prefix" > "$work/too-new.log" 2>&1; then
  echo "find_package(atracer 9.0) should fail"; exit 1
fi
if [ -n "$python" ]; then
  PYTHONPATH="$work/prefix/lib/python3/dist-packages" "$python" -c \
    "import atracer; print('python: atracer', atracer.__version__, 'from', atracer.__file__); assert 'sbvh' in atracer.structures()"
  case $(PYTHONPATH="$work/prefix/lib/python3/dist-packages" "$python" -c "import atracer; print(atracer.__file__)") in
    "$work/prefix/lib/python3/dist-packages/atracer/"*) ;;
    *) echo "the module was not imported from the prefix"; exit 1 ;;
  esac
fi
echo "package: OK"
