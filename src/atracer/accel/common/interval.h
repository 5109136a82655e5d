#pragma once
/// \file Helpers for traversals that clip a ray interval against planes
/// (BIH, SBIH, SBIH2, kd-tree), conservative in float like the slab test.
#include <cmath>

#include "atracer/core/ray.h"

namespace atracer {

/// t moved up by the slab-test padding (a bound that must not shrink the interval from above).
inline float pad_up(float t) { return t >= 0.0f ? t * kSlabPad : t * (2.0f - kSlabPad); }
/// t moved down by the same amount (a lower bound).
inline float pad_down(float t) { return t >= 0.0f ? t * (2.0f - kSlabPad) : t * kSlabPad; }
/// a < b ? a : b: a NaN bound (origin in the plane, ray parallel to it) leaves b unchanged.
inline float min_bound(float a, float b) { return a < b ? a : b; }
inline float max_bound(float a, float b) { return a > b ? a : b; }

/// Clips [tn, tf] to the scene box (closed); false when the ray misses it.
inline bool clip_to_box(const BBox& b, const RayPrecomp& r, float& tn, float& tf) {
  for (int a = 0; a < 3; ++a) {
    const float lo = r.sign[a] ? b.hi[a] : b.lo[a];
    const float hi = r.sign[a] ? b.lo[a] : b.hi[a];
    tn = max_bound(pad_down((lo - r.org[a]) * r.inv_dir[a]), tn);
    tf = min_bound(pad_up((hi - r.org[a]) * r.inv_dir[a]), tf);
  }
  return tn <= tf;
}

}  // namespace atracer
