add_executable(structures_bench structures_bench.cpp)
target_link_libraries(structures_bench PRIVATE atracer_lib atracer_warnings)
set_target_properties(structures_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})

find_package(benchmark REQUIRED)
add_executable(triangle_bench triangle_bench.cpp)
target_link_libraries(triangle_bench PRIVATE atracer_lib atracer_warnings benchmark::benchmark)
set_target_properties(triangle_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})

add_executable(load_bench load_bench.cpp)
target_link_libraries(load_bench PRIVATE atracer_lib atracer_warnings benchmark::benchmark)
target_compile_definitions(load_bench PRIVATE ATRACER_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
set_target_properties(load_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})

add_executable(watertight_bench watertight_bench.cpp)
target_link_libraries(watertight_bench PRIVATE atracer_lib atracer_warnings)
set_target_properties(watertight_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})

# The C++ baseline of bench/python_bench.py: the public API alone.
add_executable(api_bench api_bench.cpp)
target_link_libraries(api_bench PRIVATE atracer::atracer atracer_warnings)
set_target_properties(api_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})

add_executable(parallel_bench parallel_bench.cpp)
target_link_libraries(parallel_bench PRIVATE atracer_lib atracer_warnings benchmark::benchmark)
# oneTBB (libtbb-dev, set-up script) for the pool-against-TBB comparison.
find_package(TBB CONFIG QUIET)
if(TBB_FOUND)
  target_link_libraries(parallel_bench PRIVATE TBB::tbb)
  target_compile_definitions(parallel_bench PRIVATE ATRACER_HAVE_TBB=1)
else()
  target_compile_definitions(parallel_bench PRIVATE ATRACER_HAVE_TBB=0)
endif()
set_target_properties(parallel_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})

# glTF (issue 45): .glb load MB/s and skinning (plus refit) of a 1M-vertex character.
add_executable(gltf_bench gltf_bench.cpp)
target_link_libraries(gltf_bench PRIVATE atracer_lib atracer_warnings benchmark::benchmark)
target_include_directories(gltf_bench PRIVATE ${PROJECT_SOURCE_DIR}/tests)  # gltf_writer.h, the tests' glTF writer
set_target_properties(gltf_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
