#pragma once
/// \file Scalar ray/box slab test shared by the scalar traversals.
#include <algorithm>

#include "atracer/core/bbox.h"
#include "atracer/core/ray.h"

namespace atracer {

/// Slab test (Kay and Kajiya 1986) against [tmin, tmax], conservative in
/// float (the far distance is padded, Ize 2013). Writes the entry distance.
inline bool intersect_box(const BBox& b, const RayPrecomp& r, float tmin, float tmax, float& t_near) {
  const float x0 = (b.lo.x - r.org.x) * r.inv_dir.x, x1 = (b.hi.x - r.org.x) * r.inv_dir.x;
  const float y0 = (b.lo.y - r.org.y) * r.inv_dir.y, y1 = (b.hi.y - r.org.y) * r.inv_dir.y;
  const float z0 = (b.lo.z - r.org.z) * r.inv_dir.z, z1 = (b.hi.z - r.org.z) * r.inv_dir.z;
  const float tn = std::max(std::max(std::min(x0, x1), std::min(y0, y1)), std::max(std::min(z0, z1), tmin));
  const float tf = std::min(std::min(std::max(x0, x1), std::max(y0, y1)) , std::max(z0, z1)) * kSlabPad;
  t_near = tn;
  return tn <= std::min(tf, tmax);
}

}  // namespace atracer
