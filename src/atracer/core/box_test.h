#pragma once
/// \file Scalar ray/box slab test shared by the scalar traversals.
#include <algorithm>

#include "atracer/core/bbox.h"
#include "atracer/core/ray.h"

namespace atracer {

/// Slab test (Kay and Kajiya 1986) against [tmin, tmax], conservative in
/// float (the far distance is padded, Ize 2013). Near and far planes are
/// chosen by the direction's sign; a NaN slab distance (origin in the plane of
/// an axis the ray is parallel to) leaves the interval unchanged: the `x > t`
/// form is false for NaN. Entry planes are measured from r.org_near, exit
/// planes from r.org_far (both org unless widened for the watertight test).
/// Writes the entry distance.
inline bool intersect_box(const BBox& b, const RayPrecomp& r, float tmin, float tmax, float& t_near) {
  float tn = tmin, tf = tmax;
  for (int a = 0; a < 3; ++a) {
    const float lo = r.sign[a] ? b.hi[a] : b.lo[a];
    const float hi = r.sign[a] ? b.lo[a] : b.hi[a];
    const float n = (lo - r.org_near[a]) * r.inv_dir[a];
    const float f = (hi - r.org_far[a]) * r.inv_dir[a] * kSlabPad;
    tn = n > tn ? n : tn;
    tf = f < tf ? f : tf;
  }
  t_near = tn;
  return tn <= tf;
}

}  // namespace atracer
