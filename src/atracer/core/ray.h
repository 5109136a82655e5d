#pragma once
/// \file Rays, hits and the precomputed ray data used by box tests.
#include <cstdint>
#include <limits>

#include "atracer/core/vec.h"

namespace atracer {

inline constexpr float kInfinity = std::numeric_limits<float>::infinity();
inline constexpr std::uint32_t kInvalidId = 0xffffffffu;

/// A ray org + t * dir with t in [tmin, tmax]. dir need not be normalised;
/// t is measured in units of |dir|.
struct Ray {
  Vec3 org;
  float tmin = 0.0f;
  Vec3 dir;
  float tmax = kInfinity;
};

/// Closest hit: ray parameter t, triangle id and barycentrics (u at vertex 1,
/// v at vertex 2; the hit point is (1-u-v) p0 + u p1 + v p2).
struct Hit {
  float t = kInfinity;
  std::uint32_t prim = kInvalidId;
  float u = 0.0f, v = 0.0f;
  constexpr bool valid() const { return prim != kInvalidId; }
};

/// Per-ray data for slab tests. Zero direction components are replaced by a
/// tiny signed value so that 1/d is finite and (plane - org) * inv never is
/// 0 * inf = NaN; the box test stays conservative.
struct RayPrecomp {
  Vec3 org;
  Vec3 inv_dir;
  int sign[3];  ///< 1 where the direction component is negative.

  explicit RayPrecomp(const Ray& r) : org(r.org) {
    for (int a = 0; a < 3; ++a) {
      float d = r.dir[a];
      if (d == 0.0f || !(d == d)) d = std::signbit(d) ? -1e-30f : 1e-30f;
      inv_dir[a] = 1.0f / d;
      sign[a] = inv_dir[a] < 0.0f ? 1 : 0;
    }
  }
};

/// Relative padding of the far slab distance that makes the float slab test
/// conservative (Ize 2013, "Robust BVH Ray Traversal": 1 + 2 gamma(3)).
inline constexpr float kSlabPad = 1.0f + 2.0f * 3.0f * 0.5f * std::numeric_limits<float>::epsilon() /
                                             (1.0f - 3.0f * 0.5f * std::numeric_limits<float>::epsilon());

/// Counters a traversal can increment; compiled out when ATRACER_STATS is 0.
struct TraversalStats {
  std::uint64_t rays = 0;
  std::uint64_t nodes_visited = 0;
  std::uint64_t tris_tested = 0;
  TraversalStats& operator+=(const TraversalStats& o) {
    rays += o.rays; nodes_visited += o.nodes_visited; tris_tested += o.tris_tested;
    return *this;
  }
};

}  // namespace atracer

#if defined(ATRACER_STATS) && ATRACER_STATS
#define ATRACER_COUNT(stats_ptr, field, n) \
  do { if (stats_ptr) (stats_ptr)->field += (n); } while (0)
#else
#define ATRACER_COUNT(stats_ptr, field, n) do { (void)(stats_ptr); } while (0)
#endif
