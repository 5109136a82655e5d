#pragma once
/// \file The catalog's "forest" (issue 44): instances of one mesh scattered
/// on a ground plane, a tenth of them swaying and hopping in place, the rest
/// still. The scene stores no soup (Instancing::soupless): 10,000
/// instances of a 100k-triangle mesh are a billion triangles, traced through
/// two levels from one mesh's structure and shaded through the instances
/// (InstancedFrame); --flatten makes the soup where it fits in memory.
#include <cstdint>

#include "atracer/scene/scene.h"

namespace atracer {

struct ForestParams {
  unsigned instances = 1000;  ///< Copies of the mesh, 1 to 1e6.
  unsigned frames = 8;
  std::uint64_t seed = 1;
};

/// The forest of `mesh`'s frame 0 (its soup: a scene of instances is
/// flattened first), with its materials, normals and texture coordinates.
/// Instance 0 is the ground, under the identity; instance 1 + k the k-th
/// copy, on a jittered square grid of cells 1.3 times the mesh's footprint,
/// turned about +y and scaled by 0.8-1.2 at random (from `seed`). Throws
/// Error for an empty mesh, a count out of range, or a forest whose
/// triangles hits could not number in 32 bits.
Scene make_forest(const Scene& mesh, const ForestParams& params);

}  // namespace atracer
