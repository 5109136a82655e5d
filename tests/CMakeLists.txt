find_package(GTest REQUIRED)
include(GoogleTest)

add_library(atracer_test_support INTERFACE)
target_compile_definitions(atracer_test_support INTERFACE
  ATRACER_SHARED_SCENES="${PROJECT_SOURCE_DIR}/../shared/scenes"
  ATRACER_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  ATRACER_BINARY="$<TARGET_FILE:atracer>"
  ATRACER_TEST_TMP="${CMAKE_CURRENT_BINARY_DIR}/tmp")
target_include_directories(atracer_test_support INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(atracer_test_support INTERFACE atracer_lib atracer_warnings GTest::gtest GTest::gtest_main)

foreach(name core simd scene bad_input aff ply bvh structures wide_collapse conformance render integrators cli query bench limits nothing_lost hostile_outputs hostile_inputs hostile_numbers hostile_cli watertight shading saved_structure forged_structure render_farm parallel_build rebuild_policy output_links cli_args coordinate_range updater four_way_planes two_level instanced_accel aff_instances topology forest gltf gltf_deform motion motion_render instance_motion instance_motion_render obj_fast spatial_split streamed_frames)
  # Label single_threaded: binaries whose code under test runs on one thread
  # (structures built and refitted with BuildConfig::threads = 1, loaders,
  # saved files); their only threads are the harness's brute-force reference
  # on the worker pool, which the renderer's tests also run, and the embree
  # structure's own TBB threads (an LD_PRELOAD pthread_create counter per
  # test, 2026-12-21). A race needs two threads of our code, so the TSan job
  # (preset ci-tsan, ATRACER_SINGLE_THREADED_TESTS=OFF) neither builds nor
  # runs them; ASan+UBSan and the release suite run them. (wide_collapse
  # left the list when collapse_wide's sweep went onto threads.)
  set(labels "")
  if(name MATCHES "^(conformance|structures|watertight|saved_structure|forged_structure)$")
    if(NOT ATRACER_SINGLE_THREADED_TESTS)
      continue()
    endif()
    set(labels LABELS single_threaded)
  endif()
  add_executable(${name}_test ${name}_test.cpp)
  target_link_libraries(${name}_test PRIVATE atracer_test_support)
  # The Bench.* tests read one shared `atracer bench` run (bench_test.cpp's
  # SetUpTestSuite, under a file lock): a resource lock keeps ctest from
  # starting a second one that would wait on that lock holding a slot idle
  # (75 s under ASan, 117 s under TSan); it runs other tests meanwhile. The
  # lock covers the binary's other tests too (BenchAnimation: 9 s under ASan).
  set(lock "")
  if(name STREQUAL "bench")
    set(lock RESOURCE_LOCK bench_run)
  endif()
  gtest_discover_tests(${name}_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600 FIXTURES_REQUIRED atracer_suite ${lock} ${labels})
endforeach()
# Runs after every other test (a CTest cleanup fixture): the suite must leave the
# machine's /dev/null a character device (an old atomic write renamed a regular
# file over it) and must not have written anything outside its temporary folders.
add_test(NAME Suite.DevNullIsStillACharacterDeviceAfterTheSuite COMMAND sh -c "test -c /dev/null")
set_tests_properties(Suite.DevNullIsStillACharacterDeviceAfterTheSuite PROPERTIES FIXTURES_CLEANUP atracer_suite)
add_dependencies(cli_test atracer)
add_dependencies(cli_args_test atracer)
if(MPI_CXX_FOUND)
  # Real ranks: mpirun -np 3 of the atracer binary (tests/mpi_test.cpp).
  add_executable(mpi_test mpi_test.cpp)
  target_link_libraries(mpi_test PRIVATE atracer_test_support)
  target_compile_definitions(mpi_test PRIVATE ATRACER_MPIEXEC="${MPIEXEC_EXECUTABLE}")
  add_dependencies(mpi_test atracer)
  # RUN_SERIAL: the tests share a reference render, and 3 ranks already fill the 2 cores.
  gtest_discover_tests(mpi_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600 RUN_SERIAL TRUE FIXTURES_REQUIRED atracer_suite)
endif()
add_dependencies(query_test atracer)
add_dependencies(bench_test atracer)
target_link_libraries(bench_test PRIVATE nlohmann_json::nlohmann_json)
add_dependencies(limits_test atracer)
add_dependencies(nothing_lost_test atracer)
add_dependencies(bad_input_test atracer)
add_dependencies(hostile_outputs_test atracer)
add_dependencies(hostile_inputs_test atracer)
add_dependencies(hostile_numbers_test atracer)
add_dependencies(hostile_cli_test atracer)
add_dependencies(output_links_test atracer)
target_link_libraries(hostile_outputs_test PRIVATE nlohmann_json::nlohmann_json)

# The public API through libatracer.so and nothing but <atracer/atracer.h>.
add_executable(api_test api_test.cpp)
target_link_libraries(api_test PRIVATE atracer::atracer atracer_warnings atracer_sanitizers GTest::gtest GTest::gtest_main)
gtest_discover_tests(api_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600 FIXTURES_REQUIRED atracer_suite)

if(TARGET atracer_python)
  # The Python module's pytest suite (tests/python), importing the module built here.
  add_test(NAME Python.pytest
    COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider --basetemp=${CMAKE_CURRENT_BINARY_DIR}/tmp/pytest
            ${CMAKE_CURRENT_SOURCE_DIR}/python)
  set_tests_properties(Python.pytest PROPERTIES TIMEOUT 600 FIXTURES_REQUIRED atracer_suite
    ENVIRONMENT "PYTHONPATH=${PROJECT_BINARY_DIR}/python;PYTHONDONTWRITEBYTECODE=1;ATRACER_SHARED_SCENES=${PROJECT_SOURCE_DIR}/../shared/scenes;ATRACER_BINARY=$<TARGET_FILE:atracer>")
endif()
if(NOT ATRACER_SANITIZE)
  # cmake --install into a fresh prefix, examples/raycast built against it, the installed Python module imported.
  add_test(NAME Package.InstallBuildAndRunTheExample
    COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/package/check_install.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR}
            ${CMAKE_CURRENT_BINARY_DIR}/tmp/package $<$<TARGET_EXISTS:atracer_python>:${Python_EXECUTABLE}>)
  set_tests_properties(Package.InstallBuildAndRunTheExample PROPERTIES TIMEOUT 600 FIXTURES_REQUIRED atracer_suite)
endif()
