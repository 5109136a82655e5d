#pragma once
/// \file Rays, hits and the precomputed ray data used by box tests.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>

#include "atracer/core/vec.h"

namespace atracer {

inline constexpr float kInfinity = std::numeric_limits<float>::infinity();
inline constexpr std::uint32_t kInvalidId = 0xffffffffu;
/// The range of rays the float triangle tests answer correctly (with vertices
/// within +-1e10, README "Coordinate range"): origin and direction components
/// within +-kMaxRayCoordinate (Embree asserts 1.844e18 besides), and a
/// direction whose largest |component| is at least kMinRayDirection, so that
/// t (in units of |dir|) and the watertight test's t * det stay below float's
/// 3.4e38 for every hit within the scene; see ray_is_traceable.
inline constexpr float kMaxRayCoordinate = 1e12f;
inline constexpr float kMinRayDirection = 1e-3f;

/// A ray org + t * dir with t in [tmin, tmax]. dir need not be normalised;
/// t is measured in units of |dir|.
struct Ray {
  Vec3 org;
  float tmin = 0.0f;
  Vec3 dir;
  float tmax = kInfinity;
};

/// Whether every structure, Embree included, can trace r: origin and direction
/// finite and within kMaxRayCoordinate, a direction with a component of at
/// least kMinRayDirection (never zero or subnormal: Embree's reciprocals of
/// subnormals gave NaN hits), 0 <= tmin <= tmax with tmin finite (tmax may be
/// inf), no NaN. Callers reject other rays before any back end
/// (ray_untraceable_reason says why).
inline bool ray_is_traceable(const Ray& r) {
  auto in_range = [](const Vec3& v) {
    return std::fabs(v.x) <= kMaxRayCoordinate && std::fabs(v.y) <= kMaxRayCoordinate && std::fabs(v.z) <= kMaxRayCoordinate;
  };
  const bool has_direction = std::fabs(r.dir.x) >= kMinRayDirection || std::fabs(r.dir.y) >= kMinRayDirection ||
                             std::fabs(r.dir.z) >= kMinRayDirection;
  return in_range(r.org) && in_range(r.dir) && has_direction && r.tmin >= 0 && r.tmin <= r.tmax &&
         r.tmin < kInfinity;  // false for NaN in any of them
}

/// Why ray_is_traceable(r) is false, naming the field ("tmin is negative"); nullptr when it is true.
inline const char* ray_untraceable_reason(const Ray& r) {
  auto finite = [](const Vec3& v) { return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z); };
  auto in_range = [](const Vec3& v) {
    return std::fabs(v.x) <= kMaxRayCoordinate && std::fabs(v.y) <= kMaxRayCoordinate && std::fabs(v.z) <= kMaxRayCoordinate;
  };
  if (!finite(r.org)) return "the origin is not finite";
  if (!finite(r.dir)) return "the direction is not finite";
  if (!in_range(r.org)) return "an origin coordinate lies beyond +-1e12";
  if (!in_range(r.dir)) return "a direction component lies beyond +-1e12";
  if (std::isnan(r.tmin)) return "tmin is NaN";
  if (std::isnan(r.tmax)) return "tmax is NaN";
  if (r.tmin < 0) return "tmin is negative (rays start at tmin >= 0)";
  if (!(r.tmin < kInfinity)) return "tmin is infinite";
  if (r.tmin > r.tmax) return "tmin is greater than tmax";
  if (!ray_is_traceable(r)) return "the direction is zero or shorter than 1e-3 (its largest component)";
  return nullptr;
}

/// Closest hit: ray parameter t, triangle id and barycentrics (u at vertex 1,
/// v at vertex 2; the hit point is (1-u-v) p0 + u p1 + v p2).
struct Hit {
  float t = kInfinity;
  std::uint32_t prim = kInvalidId;
  float u = 0.0f, v = 0.0f;
  constexpr bool valid() const { return prim != kInvalidId; }
};

/// What is given at a triangle's corners (normals, texture coordinates) at
/// the hit's point: corner 0 weighs 1 - u - v, corner 1 u, corner 2 v.
template <class T>
T at_hit(const Hit& h, const T& a, const T& b, const T& c) {
  return a * (1 - h.u - h.v) + b * h.u + c * h.v;
}

/// Per-ray data for slab tests. A zero direction component gives an
/// infinite inverse; (plane - org) * inv is then NaN exactly when the origin
/// lies in that plane, and box tests ignore NaN slab distances, so a ray
/// lying in a box face counts as inside that slab (boxes are closed).
///
/// Box tests measure entry planes from org_near and exit planes from org_far.
/// Both are org, except in watertight mode: widen(pad) moves them by pad
/// (at least one ulp) so that every plane lies pad further out, which keeps
/// the box test conservative with respect to the watertight triangle test.
struct RayPrecomp {
  Vec3 org;
  Vec3 inv_dir;
  Vec3 org_near, org_far;
  int sign[3];  ///< 1 where the direction component is negative (or -0).

  explicit RayPrecomp(const Ray& r) : org(r.org), org_near(r.org), org_far(r.org) {
    for (std::size_t a = 0; a < 3; ++a) {
      inv_dir[a] = 1.0f / r.dir[a];
      sign[a] = std::signbit(r.dir[a]) ? 1 : 0;
    }
  }
  /// Moves every box plane at least pad outwards for this ray (pad > 0; 0 leaves it exact).
  void widen(float pad) {
    if (!(pad > 0.0f)) return;
    for (std::size_t a = 0; a < 3; ++a) {
      // Entry planes: lo - pad (sign 0) or hi + pad (sign 1), i.e. measured from
      // org +- pad. |o| 2^-23 is at least one ulp of o, so the rounded sum
      // o +- q still lies at least pad (and half an ulp) away from o.
      const float q = pad + std::fabs(org[a]) * 0x1p-23f;
      const float up = org[a] + q, down = org[a] - q;
      org_near[a] = sign[a] ? down : up;
      org_far[a] = sign[a] ? up : down;
    }
  }
};

/// Relative padding of the far slab distance that makes the float slab test
/// conservative (Ize 2013, "Robust BVH Ray Traversal": 1 + 2 gamma(3)).
inline constexpr float kSlabPad = 1.0f + 2.0f * 3.0f * 0.5f * std::numeric_limits<float>::epsilon() /
                                             (1.0f - 3.0f * 0.5f * std::numeric_limits<float>::epsilon());

/// Box culling compares entry distances with tmax times this factor, not
/// tmax itself. intersect_triangle()'s t carries rounding error (about 2e-5
/// relative seen on sliver triangles far from the origin of the ray), so a
/// triangle's t can lie slightly before the exact entry of its box; the slack
/// keeps every structure's answer equal to brute force's for such triangles.
inline constexpr float kCullPad = 1.0f + 1.0f / 4096.0f;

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
