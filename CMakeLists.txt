cmake_minimum_required(VERSION 3.25)
project(atracer VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()

option(ATRACER_STATS "Compile traversal counters (nodes visited, triangles tested)" ON)
option(ATRACER_NATIVE "Compile for the build machine's best instruction set (-march=native)" ON)
option(ATRACER_BUILD_TESTS "Build the test suite" ON)
option(ATRACER_SINGLE_THREADED_TESTS "Build the test binaries labelled single_threaded (preset ci-tsan leaves them out)" ON)
option(ATRACER_BUILD_BENCHMARKS "Build the Google Benchmark targets" ON)
option(ATRACER_FUZZ "Build the libFuzzer targets (clang; preset 'fuzz')" OFF)
set(ATRACER_SANITIZE "" CACHE STRING "Sanitizers: '', 'address,undefined' or 'thread'")

include(cmake/flags.cmake)

find_package(Threads REQUIRED)
find_package(tinyobjloader REQUIRED)
find_package(TinyGLTF REQUIRED)  # Debian's libtinygltf-dev: a shared library with its CMake package
find_package(nlohmann_json 3 REQUIRED)
option(ATRACER_WITH_EMBREE "Build the 'embree' structure when Embree 3 is found" ON)
if(ATRACER_WITH_EMBREE)
  find_package(embree 3 QUIET)
endif()
option(ATRACER_WITH_MPI "Build the MPI back end of 'atracer render' when Open MPI is found" ON)
if(ATRACER_WITH_MPI AND NOT ATRACER_SANITIZE)  # sanitizers: Open MPI's own allocations and threads are not ours to check
  set(MPI_CXX_SKIP_MPICXX ON)  # the C API only: no deprecated C++ bindings library
  find_package(MPI 3.0 COMPONENTS CXX QUIET)
endif()
find_package(SDL2 QUIET)
find_package(tinyexr QUIET)
find_path(XXHASH_INCLUDE_DIR xxhash.h REQUIRED)  # libxxhash-dev: the saved-structure checksums
find_library(XXHASH_LIBRARY xxhash REQUIRED)
find_path(STB_INCLUDE_DIR stb_image_write.h PATH_SUFFIXES stb REQUIRED)
find_library(STB_LIBRARY stb REQUIRED)
add_library(stb_external INTERFACE)
target_include_directories(stb_external SYSTEM INTERFACE ${STB_INCLUDE_DIR})
target_link_libraries(stb_external INTERFACE ${STB_LIBRARY})

include(GNUInstallDirs)
add_subdirectory(src)
add_subdirectory(apps/atracer)

option(ATRACER_PYTHON "Build the Python module 'atracer' (pybind11, for /usr/bin/python3)" ON)
if(ATRACER_PYTHON AND NOT ATRACER_SANITIZE)  # a sanitized extension needs its runtime preloaded into python
  # Debian's interpreter, not whichever python3 is first on PATH (pyenv, venvs).
  set(Python_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Interpreter the module is built for")
  find_package(Python 3 COMPONENTS Interpreter Development.Module QUIET)
  if(Python_FOUND)
    find_package(pybind11 CONFIG QUIET)
  endif()
  if(pybind11_FOUND)
    add_subdirectory(python)
  else()
    message(STATUS "atracer: pybind11 or the Python headers not found; the Python module is not built")
  endif()
endif()

include(cmake/install.cmake)

if(ATRACER_FUZZ)
  add_subdirectory(fuzz)
endif()

if(ATRACER_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()

if(ATRACER_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
