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
    tn = max_bound(pad_down((lo - r.org_near[a]) * r.inv_dir[a]), tn);
    tf = min_bound(pad_up((hi - r.org_far[a]) * r.inv_dir[a]), tf);
  }
  return tn <= tf;
}

}  // namespace atracer

#include "atracer/simd/simd.h"

namespace atracer {

/// pad_up / pad_down on four lanes.
inline simd::vfloat<4> pad_up(simd::vfloat<4> t) {
  using F = simd::vfloat<4>;
  return simd::select(t >= F::broadcast(0.0f), t * F::broadcast(kSlabPad), t * F::broadcast(2.0f - kSlabPad));
}
inline simd::vfloat<4> pad_down(simd::vfloat<4> t) {
  using F = simd::vfloat<4>;
  return simd::select(t >= F::broadcast(0.0f), t * F::broadcast(2.0f - kSlabPad), t * F::broadcast(kSlabPad));
}

/// Clips the ray interval [tn, tf] to four intervals [lo_c, hi_c] on axis a
/// at once; returns the lanes whose clipped interval is not empty. Watertight:
/// entry planes from r.org_near, exit planes from r.org_far (else both r.org,
/// which they equal, in one register).
template <bool Watertight>
inline unsigned clip_four(simd::vfloat<4> lo, simd::vfloat<4> hi, const RayPrecomp& r, int a, float tn, float tf,
                          simd::vfloat<4>& tn_out, simd::vfloat<4>& tf_out) {
  using F = simd::vfloat<4>;
  const bool negative = r.sign[a] != 0;
  const F iv = F::broadcast(r.inv_dir[a]);
  const F on = F::broadcast(Watertight ? r.org_near[a] : r.org[a]);
  const F of = Watertight ? F::broadcast(r.org_far[a]) : on;
  const F t_enter = ((negative ? hi : lo) - on) * iv, t_exit = ((negative ? lo : hi) - of) * iv;
  // max(x, bound) with x first: a NaN x (origin in the plane) keeps the bound.
  tn_out = simd::max(pad_down(t_enter), F::broadcast(tn));
  tf_out = simd::min(pad_up(t_exit), F::broadcast(tf));
  return (tn_out <= tf_out).bits();
}

}  // namespace atracer
