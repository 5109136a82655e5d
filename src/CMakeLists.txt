# The atracer library: core, simd, scene, accel, render, app (see docs/architecture.md).
# Re-run configure when the catalog changes, so the compiled-in copy stays current.
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/scenes/catalog.json)
file(READ ${PROJECT_SOURCE_DIR}/scenes/catalog.json ATRACER_CATALOG_JSON)
configure_file(${CMAKE_CURRENT_SOURCE_DIR}/atracer/scene/builtin_catalog.cpp.in
               ${CMAKE_CURRENT_BINARY_DIR}/builtin_catalog.cpp @ONLY)

add_library(atracer_lib STATIC
  atracer/util/file_io.cpp
  atracer/util/memory.cpp
  atracer/core/affine_motion.cpp
  atracer/scene/scene.cpp
  atracer/scene/texture.cpp
  atracer/scene/obj_loader.cpp
  atracer/scene/obj_tinyobj.cpp
  atracer/scene/obj_text.cpp
  atracer/scene/frame_files.cpp
  atracer/scene/aff_loader.cpp
  atracer/scene/aff_lexer.cpp
  atracer/scene/aff_instances.cpp
  atracer/scene/aff_keyframes.cpp
  atracer/scene/aff_tessellation.cpp
  atracer/scene/tessellate.cpp
  atracer/scene/ply_direct.cpp
  atracer/scene/ply_format.cpp
  atracer/scene/ply_loader.cpp
  atracer/scene/ply_sequence.cpp
  atracer/scene/streamed_frames.cpp
  atracer/scene/spline.cpp
  atracer/scene/instancing.cpp
  atracer/scene/instanced_frame.cpp
  atracer/scene/forest.cpp
  atracer/scene/gltf_accessors.cpp
  atracer/scene/gltf_animation.cpp
  atracer/scene/gltf_deform.cpp
  atracer/scene/gltf_mesh.cpp
  atracer/scene/gltf_view.cpp
  atracer/scene/gltf_material.cpp
  atracer/scene/gltf_loader.cpp
  atracer/scene/procedural.cpp
  atracer/scene/procedural_animate.cpp
  atracer/scene/catalog.cpp
  atracer/scene/scene_request.cpp
  ${CMAKE_CURRENT_BINARY_DIR}/builtin_catalog.cpp
  atracer/accel/accel.cpp
  atracer/accel/motion_accel.cpp
  atracer/accel/serialize.cpp
  atracer/accel/brute/brute.cpp
  atracer/accel/brute/brute_mb.cpp
  atracer/accel/bvh/binned_sah.cpp
  atracer/accel/bvh/sah_bins.cpp
  atracer/accel/bvh/spatial_bins.cpp
  atracer/accel/bvh/spatial_sah.cpp
  atracer/accel/bvh/bvh.cpp
  atracer/accel/sbvh/sbvh.cpp
  atracer/accel/bvh8/bvh8.cpp
  atracer/accel/bvh8/bvh8_packet.cpp
  atracer/accel/bvh8/bvh8_mb.cpp
  atracer/accel/bih/bih.cpp
  atracer/accel/bih/bih_builder.cpp
  atracer/accel/sbih/four_way_planes.cpp
  atracer/accel/sbih/four_way_sah.cpp
  atracer/accel/sbih/sbih.cpp
  atracer/accel/sbih2/sbih2.cpp
  atracer/accel/kdtree/kdtree.cpp
  atracer/accel/kdtree/kdtree_builder.cpp
  atracer/accel/two_level/two_level.cpp
  atracer/accel/two_level/two_level_batch.cpp
  atracer/accel/two_level/instanced_accel.cpp
  atracer/anim/updater.cpp
  atracer/anim/shutter.cpp
  atracer/render/image.cpp
  atracer/render/renderer.cpp
  atracer/render/encode.cpp
  atracer/render/integrators.cpp
  atracer/app/options.cpp
  atracer/app/stats_writer.cpp
  atracer/app/render_job.cpp
  atracer/app/render_farm.cpp
  atracer/app/render_coordinator.cpp
  atracer/app/query.cpp
  atracer/app/bench_options.cpp
  atracer/app/bench_thesis.cpp
  atracer/app/bench_motion.cpp
  atracer/app/bench_scale.cpp
  atracer/app/bench_figures.cpp
  atracer/app/bench_measure.cpp
  atracer/app/bench_report.cpp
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
  target_sources(atracer_lib PRIVATE atracer/accel/embree/embree.cpp atracer/accel/embree/embree_device.cpp atracer/accel/embree/embree_instanced.cpp
    atracer/accel/embree/embree_motion.cpp)
  target_link_libraries(atracer_lib PRIVATE embree)
  target_compile_definitions(atracer_lib PUBLIC ATRACER_HAVE_EMBREE=1)
  message(STATUS "atracer: building the 'embree' structure (Embree ${embree_VERSION})")
else()
  message(STATUS "atracer: Embree 3 not found; the 'embree' structure is unavailable")
endif()
# The MPI back end of `atracer render` (app/mpi_render.h): only the program links
# it, never libatracer.so or the Python module.
if(MPI_CXX_FOUND)
  add_library(atracer_mpi STATIC atracer/app/mpi_render.cpp)
  target_link_libraries(atracer_mpi PRIVATE MPI::MPI_CXX)
  message(STATUS "atracer: building the MPI back end (MPI ${MPI_CXX_VERSION})")
else()
  add_library(atracer_mpi STATIC atracer/app/mpi_render_stub.cpp)
  message(STATUS "atracer: MPI not found (or a sanitizer build); atracer render runs as one process only")
endif()
target_link_libraries(atracer_mpi PUBLIC atracer_lib PRIVATE atracer_warnings)

configure_file(${CMAKE_CURRENT_SOURCE_DIR}/atracer/version.h.in ${CMAKE_CURRENT_BINARY_DIR}/include/atracer/version.h @ONLY)
target_include_directories(atracer_lib PUBLIC ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_CURRENT_BINARY_DIR}/include)
# PIC: the same objects go into libatracer.so and the Python module. GCC would
# otherwise assume any global function may be interposed and stop inlining.
set_target_properties(atracer_lib PROPERTIES POSITION_INDEPENDENT_CODE ON)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  target_compile_options(atracer_lib PRIVATE -fno-semantic-interposition)
endif()
target_include_directories(atracer_lib SYSTEM PRIVATE ${XXHASH_INCLUDE_DIR})
target_link_libraries(atracer_lib PRIVATE ${XXHASH_LIBRARY})
target_compile_definitions(atracer_lib PUBLIC ATRACER_STATS=$<BOOL:${ATRACER_STATS}>
  PRIVATE ATRACER_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(atracer_lib
  PUBLIC atracer_arch atracer_sanitizers Threads::Threads
  PRIVATE atracer_warnings tinyobjloader::tinyobjloader TinyGLTF::TinyGLTF nlohmann_json::nlohmann_json stb_external)

# The installed library: libatracer.so, the public API of <atracer/atracer.h>
# over the static core (linked in privately: a consumer needs none of its
# dependencies). Exported as atracer::atracer; see docs/architecture.md.
add_library(atracer_api SHARED atracer/api/structure.cpp atracer/api/animation.cpp)
add_library(atracer::atracer ALIAS atracer_api)
set_target_properties(atracer_api PROPERTIES OUTPUT_NAME atracer EXPORT_NAME atracer
  VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}.${PROJECT_VERSION_MINOR})
target_include_directories(atracer_api PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}>
  $<BUILD_INTERFACE:${CMAKE_CURRENT_BINARY_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_compile_features(atracer_api PUBLIC cxx_std_20)
target_link_libraries(atracer_api PRIVATE atracer_lib atracer_warnings)
