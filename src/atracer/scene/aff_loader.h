#pragma once
/// \file BART's AFF (Animated File Format; Lext, Assarsson and Moeller 2001),
/// an extension of NFF: view `v`, background `b`, ambient `am`, lights `l`,
/// materials `f`/`fm`, polygons `p`, polygon patches `pp`, meshes `m`
/// (vertices, normals, texture coordinates with a PPM texture, triangles),
/// static `xs` and animated `x NAME` transforms over `{ }` blocks, includes
/// `i`, the animation header `a start end frames` and keyframe blocks
/// `k NAME { transl | rot | scale N keys }` with Kochanek-Bartels splines.
/// The camera is animated by `k camera` (eye = translation, view = rotation
/// of -z, up = rotation of +y). Every malformed construct is an Error naming
/// the file, the line and what was expected.
#include <string>

#include "atracer/scene/scene.h"

namespace atracer {

/// Loads an AFF scene with its includes; frames are evaluated on demand.
Scene load_aff(const std::string& path);

/// Frame f's time: start + (end - start) f / (frames - 1).
float aff_frame_time(float start, float end, std::size_t frames, std::size_t frame);

}  // namespace atracer
