# A program that uses an installed atracer:
#   cmake -S examples/raycast -B build-raycast -DCMAKE_PREFIX_PATH=PREFIX
#   cmake --build build-raycast && build-raycast/raycast [SCENE] [STRUCTURE]
cmake_minimum_required(VERSION 3.20)
project(raycast LANGUAGES CXX)
find_package(atracer 0.1 CONFIG REQUIRED)
add_executable(raycast main.cpp)
target_link_libraries(raycast PRIVATE atracer::atracer)
