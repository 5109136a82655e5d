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

/// Moeller and Trumbore 1997, "Fast, minimum storage ray/triangle intersection".
/// Accepts t in (tmin, tmax) strictly inside the current best interval and
/// barycentrics u, v >= 0 with u + v <= 1. Two-sided. Every structure and the
/// brute-force reference call this same function, so the t of one triangle is
/// bit-identical across structures.
/// \returns true and writes t, u, v when the ray hits closer than tmax.
inline bool intersect_triangle(const Vec3& org, const Vec3& dir, float tmin, float tmax, const Vec3& p0,
                               const Vec3& p1, const Vec3& p2, float& t_out, float& u_out, float& v_out) {
  const Vec3 e1 = p1 - p0;
  const Vec3 e2 = p2 - p0;
  const Vec3 pv = cross(dir, e2);
  const float det = dot(e1, pv);
  if (det == 0.0f || !(det == det)) return false;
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
