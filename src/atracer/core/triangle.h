#pragma once
/// \file Triangles and the two ray/triangle tests every structure shares:
/// Moeller-Trumbore (the default) and the watertight test of Woop, Benthin
/// and Wald (--watertight).
#include <algorithm>
#include <limits>
#include <utility>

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
/// Its padding on an axis: kBoundsPadRelative times the larger magnitude of
/// the axis's two bounds, plus kBoundsPadAbsolute (PackedTriangles' SIMD
/// refit computes the same, lane by lane).
inline constexpr float kBoundsPadRelative = 4e-7f, kBoundsPadAbsolute = 1e-37f;
inline BBox conservative_bounds(const Triangle& t) {
  BBox b = t.bounds();
  for (int a = 0; a < 3; ++a) {
    const float pad = kBoundsPadRelative * std::max(std::fabs(b.lo[a]), std::fabs(b.hi[a])) + kBoundsPadAbsolute;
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

/// Per-ray data of the watertight test (Woop, Benthin and Wald 2013,
/// "Watertight Ray/Triangle Intersection", JCGT 2(1)): kz is the axis where
/// |dir| is largest, kx and ky the other two (swapped when dir[kz] < 0 so a
/// triangle's winding keeps its sign), and (sx, sy, sz) the shear and scale
/// that map dir to (0, 0, 1).
struct ShearedRay {
  Vec3 org;
  int kx = 0, ky = 1, kz = 2;
  float sx = 0.0f, sy = 0.0f, sz = 1.0f;

  ShearedRay() = default;
  explicit ShearedRay(const Ray& r) : org(r.org) {
    const float ax = std::fabs(r.dir.x), ay = std::fabs(r.dir.y), az = std::fabs(r.dir.z);
    kz = ax > ay ? (ax > az ? 0 : 2) : (ay > az ? 1 : 2);
    kx = kz == 2 ? 0 : kz + 1;
    ky = kx == 2 ? 0 : kx + 1;
    if (r.dir[kz] < 0.0f) std::swap(kx, ky);
    sx = r.dir[kx] / r.dir[kz];
    sy = r.dir[ky] / r.dir[kz];
    sz = 1.0f / r.dir[kz];
  }
};

/// The 2D edge functions of the watertight test for vertices already moved to
/// the ray's origin and sheared: e0 for edge p1-p2 (the weight of p0), e1 for
/// p2-p0, e2 for p0-p1. An edge shared by two triangles gives the same value
/// with opposite sign in both, bit for bit (the same products, subtracted in
/// the other order), so a ray can never slip between them. A value that is
/// exactly 0 in float is recomputed in double, where the products of floats
/// are exact and the sign of the difference is right.
inline void watertight_edges(float ax, float ay, float bx, float by, float cx, float cy, float& e0, float& e1, float& e2) {
  e0 = cx * by - cy * bx;
  e1 = ax * cy - ay * cx;
  e2 = bx * ay - by * ax;
  if (e0 == 0.0f || e1 == 0.0f || e2 == 0.0f) {
    const auto dax = static_cast<double>(ax), day = static_cast<double>(ay), dbx = static_cast<double>(bx);
    const auto dby = static_cast<double>(by), dcx = static_cast<double>(cx), dcy = static_cast<double>(cy);
    e0 = static_cast<float>(dcx * dby - dcy * dbx);
    e1 = static_cast<float>(dax * dcy - day * dcx);
    e2 = static_cast<float>(dbx * day - dby * dax);
  }
}

/// The watertight test (Woop, Benthin and Wald 2013), two-sided: a ray through
/// a shared edge or vertex of a closed mesh hits at least one of the triangles
/// there. Same contract as intersect_triangle(): t in (tmin, tmax), u at p1,
/// v at p2; zero-area triangles and rays in the triangle's plane miss (det 0).
/// It is conservative, not exact: a ray a few ulps outside an edge may hit, so
/// box tests widen by watertight_box_pad() in this mode.
inline bool intersect_triangle_watertight(const ShearedRay& r, float tmin, float tmax, const Vec3& p0, const Vec3& p1,
                                          const Vec3& p2, float& t_out, float& u_out, float& v_out) {
  const Vec3 a = p0 - r.org, b = p1 - r.org, c = p2 - r.org;
  const float ax = a[r.kx] - r.sx * a[r.kz], ay = a[r.ky] - r.sy * a[r.kz];
  const float bx = b[r.kx] - r.sx * b[r.kz], by = b[r.ky] - r.sy * b[r.kz];
  const float cx = c[r.kx] - r.sx * c[r.kz], cy = c[r.ky] - r.sy * c[r.kz];
  float e0, e1, e2;
  watertight_edges(ax, ay, bx, by, cx, cy, e0, e1, e2);
  if ((e0 < 0.0f || e1 < 0.0f || e2 < 0.0f) && (e0 > 0.0f || e1 > 0.0f || e2 > 0.0f)) return false;
  const float det = e0 + e1 + e2;
  if (det == 0.0f) return false;
  const float az = r.sz * a[r.kz], bz = r.sz * b[r.kz], cz = r.sz * c[r.kz];
  const float inv_det = 1.0f / det;
  const float t = (e0 * az + e1 * bz + e2 * cz) * inv_det;
  if (!(t > tmin && t < tmax)) return false;  // also false for NaN (NaN padding lanes)
  t_out = t; u_out = e1 * inv_det; v_out = e2 * inv_det;
  return true;
}

/// How far box planes move outwards for one ray in watertight mode: the
/// sheared vertices carry a rounding error of a few ulps of |p - org| (about
/// 6 ulps: the subtraction, the shear product and difference, and the edge
/// products), so a triangle can be hit by a ray up to that far outside its
/// exact bounds. 16 ulps of the largest |coordinate - org| over the scene's
/// box bound it for every node inside that box.
inline constexpr float kWatertightPadUlps = 16.0f;
inline float watertight_box_pad(const BBox& scene, const Vec3& org) {
  if (scene.empty()) return 0.0f;
  float m = 0.0f;
  for (int a = 0; a < 3; ++a)
    m = std::max({m, std::fabs(scene.lo[a] - org[a]), std::fabs(scene.hi[a] - org[a])});
  return kWatertightPadUlps * 0.5f * std::numeric_limits<float>::epsilon() * m;
}

}  // namespace atracer
