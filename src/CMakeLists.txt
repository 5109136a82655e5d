# The atracer library: core, simd, scene, accel, render, app (see docs/architecture.md).
# Re-run configure when the catalog changes, so the compiled-in copy stays current.
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/scenes/catalog.json)
file(READ ${PROJECT_SOURCE_DIR}/scenes/catalog.json ATRACER_CATALOG_JSON)
configure_file(${CMAKE_CURRENT_SOURCE_DIR}/atracer/scene/builtin_catalog.cpp.in
               ${CMAKE_CURRENT_BINARY_DIR}/builtin_catalog.cpp @ONLY)

add_library(atracer_lib STATIC
  atracer/util/file_io.cpp
  atracer/util/memory.cpp
  atracer/scene/scene.cpp
  atracer/scene/texture.cpp
  atracer/scene/obj_loader.cpp
  atracer/scene/aff_loader.cpp
  atracer/scene/ply_loader.cpp
  atracer/scene/spline.cpp
  atracer/scene/procedural.cpp
  atracer/scene/catalog.cpp
  ${CMAKE_CURRENT_BINARY_DIR}/builtin_catalog.cpp
  atracer/accel/accel.cpp
  atracer/accel/serialize.cpp
  atracer/accel/brute/brute.cpp
  atracer/accel/bvh/binned_sah.cpp
  atracer/accel/bvh/bvh.cpp
  atracer/accel/sbvh/sbvh.cpp
  atracer/accel/bih/bih.cpp
  atracer/accel/sbih/four_way_sah.cpp
  atracer/accel/sbih/sbih.cpp
  atracer/accel/sbih2/sbih2.cpp
  atracer/accel/kdtree/kdtree.cpp
  atracer/render/image.cpp
  atracer/render/renderer.cpp
  atracer/render/integrators.cpp
  atracer/app/options.cpp
  atracer/app/stats_writer.cpp
  atracer/app/render_job.cpp
  atracer/app/query.cpp
  atracer/app/bench.cpp
)
if(tinyexr_FOUND)
  target_link_libraries(atracer_lib PRIVATE tinyexr::tinyexr)
  target_compile_definitions(atracer_lib PRIVATE ATRACER_HAVE_EXR=1)
endif()
if(SDL2_FOUND)
  target_sources(atracer_lib PRIVATE atracer/app/viewer.cpp)
  target_link_libraries(atracer_lib PRIVATE SDL2::SDL2)
  message(STATUS "atracer: building the viewer (SDL2 ${SDL2_VERSION})")
else()
  target_sources(atracer_lib PRIVATE atracer/app/viewer_stub.cpp)
  message(STATUS "atracer: SDL2 not found; the viewer is unavailable")
endif()
if(embree_FOUND)
  target_sources(atracer_lib PRIVATE atracer/accel/embree/embree.cpp)
  target_link_libraries(atracer_lib PRIVATE embree)
  target_compile_definitions(atracer_lib PUBLIC ATRACER_HAVE_EMBREE=1)
  message(STATUS "atracer: building the 'embree' structure (Embree ${embree_VERSION})")
else()
  message(STATUS "atracer: Embree 3 not found; the 'embree' structure is unavailable")
endif()
target_include_directories(atracer_lib PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_include_directories(atracer_lib SYSTEM PRIVATE ${XXHASH_INCLUDE_DIR})
target_compile_definitions(atracer_lib PUBLIC ATRACER_STATS=$<BOOL:${ATRACER_STATS}>
  PRIVATE ATRACER_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(atracer_lib
  PUBLIC atracer_arch atracer_sanitizers Threads::Threads
  PRIVATE atracer_warnings tinyobjloader::tinyobjloader nlohmann_json::nlohmann_json stb_external)
