#pragma once
/// \file Triangles and the Moeller-Trumbore ray/triangle test.
#include "atracer/core/bbox.h"
#include "atracer/core/ray.h"

namespace atracer {

/// A triangle as three corner positions.
struct Triangle {
  Vec3 p0, p1, p2;
  BBox bounds() const { BBox b; b.extend(p0); b.extend(p1); b.extend(p2); return b; }
  Vec3 centroid() const { return (p0 + p1 + p2) * (1.0f / 3.0f); }
  Vec3 normal() const { return cross(p1 - p0, p2 - p0); }  ///< Unnormalised, |n| = 2 area.
};

/// Bounds of a triangle grown by a few ulps of its coordinates' magnitude.
/// intersect_triangle() is not exact: it can accept a ray passing a few ulps
/// outside an edge. A ray parallel to an axis meets an exact box with no
/// slack at all on that axis, so structures bound triangles with this box to
/// stay conservative with respect to the triangle test every structure shares.
inline BBox conservative_bounds(const Triangle& t) {
  BBox b = t.bounds();
  for (int a = 0; a < 3; ++a) {
    const float pad = 4e-7f * std::max(std::fabs(b.lo[a]), std::fabs(b.hi[a])) + 1e-37f;
    b.lo[a] -= pad;
    b.hi[a] += pad;
  }
  return b;
}

/// A hit is rejected when |det| is below this fraction of the determinant's
/// magnitude scale sum_i |e1_i pv_i|: then the ray lies in the triangle's
/// plane (or the triangle has no area) and det, hence t, is rounding noise.
inline constexpr float kDetRelativeEpsilon = 1e-6f;

/// Moeller and Trumbore 1997, "Fast, minimum storage ray/triangle intersection".
/// Accepts t in (tmin, tmax) strictly inside the current best interval and
/// barycentrics u, v >= 0 with u + v <= 1. Two-sided. Rays in the plane of the
/// triangle and zero-area triangles are misses (see kDetRelativeEpsilon).
/// Every structure and the brute-force reference call this same function, so
/// the t of one triangle is bit-identical across structures.
/// \returns true and writes t, u, v when the ray hits closer than tmax.
inline bool intersect_triangle(const Vec3& org, const Vec3& dir, float tmin, float tmax, const Vec3& p0,
                               const Vec3& p1, const Vec3& p2, float& t_out, float& u_out, float& v_out) {
  const Vec3 e1 = p1 - p0;
  const Vec3 e2 = p2 - p0;
  const Vec3 pv = cross(dir, e2);
  const float det = dot(e1, pv);
  const float scale = std::fabs(e1.x * pv.x) + std::fabs(e1.y * pv.y) + std::fabs(e1.z * pv.z);
  if (!(std::fabs(det) > kDetRelativeEpsilon * scale)) return false;
  const float inv_det = 1.0f / det;
  const Vec3 tv = org - p0;
  const float u = dot(tv, pv) * inv_det;
  if (!(u >= 0.0f && u <= 1.0f)) return false;
  const Vec3 qv = cross(tv, e1);
  const float v = dot(dir, qv) * inv_det;
  if (!(v >= 0.0f && u + v <= 1.0f)) return false;
  const float t = dot(e2, qv) * inv_det;
  if (!(t > tmin && t < tmax)) return false;
  t_out = t; u_out = u; v_out = v;
  return true;
}

}  // namespace atracer
