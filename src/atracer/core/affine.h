#pragma once
/// \file Affine transforms (3x4 matrices) for transform hierarchies.
#include <cmath>

#include "atracer/core/bbox.h"
#include "atracer/core/vec.h"

namespace atracer {

struct Affine {
  float m[3][4] = {{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}};

  Vec3 point(Vec3 p) const {
    return {m[0][0] * p.x + m[0][1] * p.y + m[0][2] * p.z + m[0][3],
            m[1][0] * p.x + m[1][1] * p.y + m[1][2] * p.z + m[1][3],
            m[2][0] * p.x + m[2][1] * p.y + m[2][2] * p.z + m[2][3]};
  }
  Vec3 vector(Vec3 v) const {
    return {m[0][0] * v.x + m[0][1] * v.y + m[0][2] * v.z, m[1][0] * v.x + m[1][1] * v.y + m[1][2] * v.z,
            m[2][0] * v.x + m[2][1] * v.y + m[2][2] * v.z};
  }
  /// n transformed like the facet normal of triangles transformed by this:
  /// by the cofactor matrix of the linear part, det(m) m^-T (not normalised).
  Vec3 normal(Vec3 n) const {
    const Vec3 c0{m[0][0], m[1][0], m[2][0]}, c1{m[0][1], m[1][1], m[2][1]}, c2{m[0][2], m[1][2], m[2][2]};
    return cross(c1, c2) * n.x + cross(c2, c0) * n.y + cross(c0, c1) * n.z;
  }
  /// Whether all twelve entries are finite.
  bool finite() const {
    for (const auto& row : m)
      for (float v : row)
        if (!std::isfinite(v)) return false;
    return true;
  }
  /// The box of `object`'s eight corners under this transform (unpadded; empty for an empty box).
  BBox box(const BBox& object) const {
    BBox b;
    if (object.empty()) return b;
    for (int k = 0; k < 8; ++k)
      b.extend(point({(k & 1) ? object.hi.x : object.lo.x, (k & 2) ? object.hi.y : object.lo.y, (k & 4) ? object.hi.z : object.lo.z}));
    return b;
  }
  /// The determinant of the linear part (negative: the transform mirrors).
  float determinant() const {
    return m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
           m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
  }
  /// The inverse transform, from the adjugate over the determinant (in
  /// double, rounded once to float); false where the transform is singular or
  /// the inverse is not finite.
  bool inverse(Affine& out) const {
    double a[3][3];
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) a[i][j] = static_cast<double>(m[i][j]);
    const double c00 = a[1][1] * a[2][2] - a[1][2] * a[2][1], c01 = a[1][2] * a[2][0] - a[1][0] * a[2][2],
                 c02 = a[1][0] * a[2][1] - a[1][1] * a[2][0];
    const double det = a[0][0] * c00 + a[0][1] * c01 + a[0][2] * c02;
    if (!(std::fabs(det) > 0) || !std::isfinite(det)) return false;
    const double r = 1.0 / det;
    const double inv[3][3] = {{c00 * r, (a[0][2] * a[2][1] - a[0][1] * a[2][2]) * r, (a[0][1] * a[1][2] - a[0][2] * a[1][1]) * r},
                              {c01 * r, (a[0][0] * a[2][2] - a[0][2] * a[2][0]) * r, (a[0][2] * a[1][0] - a[0][0] * a[1][2]) * r},
                              {c02 * r, (a[0][1] * a[2][0] - a[0][0] * a[2][1]) * r, (a[0][0] * a[1][1] - a[0][1] * a[1][0]) * r}};
    Affine o;
    for (int i = 0; i < 3; ++i) {
      double t = 0;
      for (int j = 0; j < 3; ++j) {
        o.m[i][j] = static_cast<float>(inv[i][j]);
        t -= inv[i][j] * static_cast<double>(m[j][3]);
      }
      o.m[i][3] = static_cast<float>(t);
      for (int j = 0; j < 4; ++j)
        if (!std::isfinite(o.m[i][j])) return false;
    }
    out = o;
    return true;
  }
  /// this * o (apply o first).
  Affine operator*(const Affine& o) const {
    Affine r;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 4; ++j) {
        r.m[i][j] = m[i][0] * o.m[0][j] + m[i][1] * o.m[1][j] + m[i][2] * o.m[2][j] + (j == 3 ? m[i][3] : 0.0f);
      }
    return r;
  }
  static Affine translate(Vec3 t) { Affine a; a.m[0][3] = t.x; a.m[1][3] = t.y; a.m[2][3] = t.z; return a; }
  static Affine scale(Vec3 s) { Affine a; a.m[0][0] = s.x; a.m[1][1] = s.y; a.m[2][2] = s.z; return a; }
  /// Rotation by angle (radians) about axis (any length; zero axis: identity).
  static Affine rotate(Vec3 axis, float angle) {
    Affine a;
    const float l = length(axis);
    if (!(l > 0)) return a;
    const Vec3 u = axis / l;
    const float c = std::cos(angle), s = std::sin(angle), t = 1 - c;
    a.m[0][0] = t * u.x * u.x + c;       a.m[0][1] = t * u.x * u.y - s * u.z; a.m[0][2] = t * u.x * u.z + s * u.y;
    a.m[1][0] = t * u.x * u.y + s * u.z; a.m[1][1] = t * u.y * u.y + c;       a.m[1][2] = t * u.y * u.z - s * u.x;
    a.m[2][0] = t * u.x * u.z - s * u.y; a.m[2][1] = t * u.y * u.z + s * u.x; a.m[2][2] = t * u.z * u.z + c;
    return a;
  }
  /// Rotation from a unit quaternion (w, x, y, z).
  static Affine from_quaternion(float w, float x, float y, float z) {
    Affine a;
    a.m[0][0] = 1 - 2 * (y * y + z * z); a.m[0][1] = 2 * (x * y - w * z);     a.m[0][2] = 2 * (x * z + w * y);
    a.m[1][0] = 2 * (x * y + w * z);     a.m[1][1] = 1 - 2 * (x * x + z * z); a.m[1][2] = 2 * (y * z - w * x);
    a.m[2][0] = 2 * (x * z - w * y);     a.m[2][1] = 2 * (y * z + w * x);     a.m[2][2] = 1 - 2 * (x * x + y * y);
    return a;
  }
};

}  // namespace atracer
