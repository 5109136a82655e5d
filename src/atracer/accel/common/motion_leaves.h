#pragma once
/// \file The leaf test of the motion-blur structures: two PackedTriangles of
/// the same leaves in the corner layout, one at the shutter's open and one at
/// its close, whose corners are lerped to the ray's time (lerp_point's
/// roundings, lane by lane; padding lanes are NaN at both ends, so at every time) and then tested as a stored pack of that layout
/// would be: edges p1 - p0 and p2 - p0 for Moeller-Trumbore, the corners for
/// the watertight test. So a triangle's t at time t is bit-identical to the
/// brute-force answer on the mesh lerped to t.
#include <cstdint>

#include "atracer/accel/common/packed_triangles.h"
#include "atracer/core/motion.h"
#include "atracer/simd/simd.h"
#include "atracer/util/force_inline.h"

namespace atracer {

template <int W>
struct MotionLeaves {
  static constexpr int kWidth = W;
  using F = simd::vfloat<W>;
  const TriPack<W>* open;
  const TriPack<W>* close;
  F time;            ///< The ray's time, broadcast.
  bool edges;        ///< Moeller-Trumbore lanes (p0, e1, e2), else the corners.

  MotionLeaves(const PackedTriangles<W>& o, const PackedTriangles<W>& c, float t, bool watertight)
      : open(o.packs().data()), close(c.packs().data()), time(F::broadcast(t)),
        edges(!watertight) {}

  /// Pack k at the ray's time, in the layout the lanes' test reads.
  ATRACER_INLINE TriPack<W> at(std::uint32_t k) const {
    const TriPack<W>& a = open[k];
    const TriPack<W>& b = close[k];
    TriPack<W> p;
    for (int ax = 0; ax < 3; ++ax) {
      const F a0 = F::load(a.p[0][ax]), a1 = F::load(a.p[1][ax]), a2 = F::load(a.p[2][ax]);
      const F c0 = a0 + (F::load(b.p[0][ax]) - a0) * time;
      const F c1 = a1 + (F::load(b.p[1][ax]) - a1) * time;
      const F c2 = a2 + (F::load(b.p[2][ax]) - a2) * time;
      c0.store(p.p[0][ax]);
      (edges ? c1 - c0 : c1).store(p.p[1][ax]);
      (edges ? c2 - c0 : c2).store(p.p[2][ax]);
    }
    for (int l = 0; l < W; ++l) p.id[l] = a.id[l];
    return p;
  }
  template <class Lanes>
  bool intersect(std::uint32_t first, std::uint32_t n, const Lanes& lanes, Ray& ray, Hit& hit) const {
    return intersect_packs<W>([this](std::uint32_t k) ATRACER_INLINE_LAMBDA { return at(k); }, first, n, lanes, ray, hit);
  }
  template <class Lanes>
  bool occluded(std::uint32_t first, std::uint32_t n, const Lanes& lanes, const Ray& ray) const {
    return occluded_packs<W>([this](std::uint32_t k) ATRACER_INLINE_LAMBDA { return at(k); }, first, n, lanes, ray);
  }
};

}  // namespace atracer
