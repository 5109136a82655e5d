#pragma once
/// \file What the tessellated spheres share: the points of a UV sphere's
/// grid. The procedural spheres (procedural.cpp: make_sphere, make_marbles)
/// and the AFF spheres `s` (aff_tessellation.cpp) lay out their vertices and
/// triangles differently (a row of vertices at each pole, or one vertex;
/// other diagonals), so only the points are shared, computed once, in one
/// place, with the same float arithmetic for both.
#include "atracer/core/vec.h"

namespace atracer {

/// The unit vector at ring `ring` of `rings` (0: the north pole +y, `rings`:
/// the south pole) and segment `seg` of `segs` around:
/// (sin theta cos phi, cos theta, sin theta sin phi) with theta = pi ring /
/// rings and phi = 2 pi seg / segs, in float.
Vec3 uv_sphere_point(unsigned ring, unsigned rings, unsigned seg, unsigned segs);

}  // namespace atracer
