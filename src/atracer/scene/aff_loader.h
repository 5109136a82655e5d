#pragma once
/// \file BART's AFF (Animated File Format; Lext, Assarsson and Moeller 2001),
/// an extension of NFF: view `v`, background `b`, ambient `am`, lights `l`,
/// materials `f`/`fm`, polygons `p`, polygon patches `pp`, meshes `m`
/// (vertices, normals, texture coordinates with a PPM texture, triangles),
/// static `xs` and animated `x NAME` transforms over `{ }` blocks, includes
/// `i`, the animation header `a start end frames` and keyframe blocks
/// `k NAME { transl | rot | scale N keys }` with Kochanek-Bartels splines,
/// textured triangles `tt` and textured patches `ttp`, animated triangle
/// patches `tpa` (per-vertex keys, linear between them), and NFF spheres `s`
/// and cones or cylinders `c`, tessellated at load (AffOptions::tessellation).
/// The camera is animated by `k camera` (eye = translation, view = rotation
/// of -z, up = rotation of +y). Every malformed construct is an Error naming
/// the file, the line and what was expected.
#include <string>

#include "atracer/scene/scene.h"

namespace atracer {

struct AffOptions {
  /// Segments around every sphere `s` and cone `c` (spheres get half as many
  /// rings); the topology is fixed for the whole animation.
  unsigned tessellation = 16;
};
inline constexpr unsigned kMinTessellation = 3, kMaxTessellation = 4096;

/// Loads an AFF scene with its includes; frames are evaluated on demand.
Scene load_aff(const std::string& path, const AffOptions& options = {});

/// Frame f's time: start + (end - start) f / (frames - 1).
float aff_frame_time(float start, float end, std::size_t frames, std::size_t frame);

}  // namespace atracer
