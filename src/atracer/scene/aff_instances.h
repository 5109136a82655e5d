#pragma once
/// \file An AFF scene's objects (issue 44): the meshes and instances that
/// its transform hierarchy makes of the soup (Scene::instancing).
///   - Each `x NAME` transform with keyframes is an anchor; so is the root,
///     for everything no animated transform moves. A transform's triangles
///     belong to its nearest anchor, baked through the static `xs`
///     transforms between them, so that the still city, kitchen or floor is
///     one mesh (one structure, built once) and not hundreds of overlapping
///     instances.
///   - An anchor's triangles are one mesh, its `tpa` triangles (keyed per
///     vertex) a second, deforming one; each mesh is one instance whose
///     transform is the anchor's world transform, frame by frame.
///   - Meshes of equal positions and indices are one mesh: a part file that
///     ten robots include under their arm transforms is built once.
/// A scene of one still mesh (no animated transform, no `tpa`) stays a
/// soup (null): two levels would gain it nothing; so does one whose
/// animated transform cannot be inverted at some frame (a scale key of 0).
/// Internal to the AFF loader.
#include <cstdint>
#include <memory>
#include <vector>

#include "atracer/scene/aff_keyframes.h"
#include "atracer/scene/instancing.h"

namespace atracer::aff {

/// The instancing of `flat`, whose frames are `frames` and whose triangle t
/// was read in transform node triangle_node[t].
std::shared_ptr<const Instancing> aff_instances(const Scene& flat, const std::shared_ptr<const AffFrames>& frames,
                                                const std::vector<std::uint32_t>& triangle_node);

}  // namespace atracer::aff
