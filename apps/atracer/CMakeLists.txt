add_executable(atracer main.cpp)
target_compile_definitions(atracer PRIVATE ATRACER_VERSION="${PROJECT_VERSION}")
target_link_libraries(atracer PRIVATE atracer_mpi atracer_lib atracer_warnings)
set_target_properties(atracer PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
