#pragma once
/// \file Unit quaternions for rotations: glTF's node rotations and the
/// instances' motion blur (core/affine_motion.h) share these.
#include <algorithm>
#include <array>
#include <cmath>

namespace atracer {

/// A rotation as a unit quaternion (x, y, z, w): glTF's order.
using Quat = std::array<float, 4>;

inline float dot(const Quat& a, const Quat& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]; }

/// q made unit; the identity for a zero or non-finite q.
inline Quat normalized(Quat q) {
  const float l = std::sqrt(dot(q, q));
  if (!(l > 0) || !std::isfinite(l)) return {0, 0, 0, 1};
  return {q[0] / l, q[1] / l, q[2] / l, q[3] / l};
}

/// Spherical interpolation from a (u = 0) to b (u = 1) along the shorter arc,
/// normalised (normalised linear interpolation where the two lie within
/// about 3.6 degrees, where slerp's weights lose precision). Either way the
/// result moves monotonically along the arc from a to b.
inline Quat slerp(Quat a, Quat b, float u) {
  float d = dot(a, b);
  if (d < 0) {
    for (float& c : b) c = -c;
    d = -d;
  }
  float wa = 1 - u, wb = u;
  if (d < 0.9995f) {
    const float th = std::acos(std::min(d, 1.0f)), s = std::sin(th);
    wa = std::sin((1 - u) * th) / s;
    wb = std::sin(u * th) / s;
  }
  return normalized({wa * a[0] + wb * b[0], wa * a[1] + wb * b[1], wa * a[2] + wb * b[2], wa * a[3] + wb * b[3]});
}

}  // namespace atracer
