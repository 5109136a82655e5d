#pragma once
/// \file Primitive references: what builders see instead of triangles.
#include <cstdint>
#include <span>
#include <vector>

#include "atracer/core/bbox.h"

namespace atracer {

/// Bounds and centroid of one primitive. Builders work on these alone, so the
/// same builder serves any primitive and tests can feed it plain boxes.
struct PrimRef {
  BBox bounds;
  Vec3 centroid;  ///< Where binning places it; make_prim_refs gives the centre of `bounds`.
};

}  // namespace atracer
