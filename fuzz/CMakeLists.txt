# libFuzzer targets (clang only): cmake --preset fuzz && cmake --build --preset fuzz; scripts/fuzz.sh runs them.
foreach(name obj ply aff catalog rays report structure gltf)
  add_executable(fuzz_${name} fuzz_${name}.cpp)
  target_link_libraries(fuzz_${name} PRIVATE atracer_lib)
  target_compile_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
endforeach()
