# Compiler settings as INTERFACE targets, never globals (see docs/architecture.md).
add_library(atracer_warnings INTERFACE)
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(atracer_warnings INTERFACE
    -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion
    -Wnon-virtual-dtor -Wold-style-cast -Woverloaded-virtual
    -Wdouble-promotion -Wformat=2 -Wimplicit-fallthrough)
endif()
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  # GCC 12 reports -Wrestrict inside libstdc++'s std::string operator+ (GCC bug 105329).
  target_compile_options(atracer_warnings INTERFACE -Wno-restrict)
endif()

add_library(atracer_arch INTERFACE)
# No FMA contraction: the scalar and SIMD triangle tests must round alike, so
# every structure's t is bit-identical to the brute-force reference's.
target_compile_options(atracer_arch INTERFACE -ffp-contract=off)
if(ATRACER_NATIVE AND CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  target_compile_options(atracer_arch INTERFACE -march=native)
endif()

add_library(atracer_sanitizers INTERFACE)
if(ATRACER_FUZZ)
  # Coverage for libFuzzer in everything the targets link.
  target_compile_options(atracer_sanitizers INTERFACE -fsanitize=fuzzer-no-link)
endif()
if(ATRACER_SANITIZE)
  target_compile_options(atracer_sanitizers INTERFACE -fsanitize=${ATRACER_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all)
  target_link_options(atracer_sanitizers INTERFACE -fsanitize=${ATRACER_SANITIZE})
endif()
