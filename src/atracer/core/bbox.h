#pragma once
/// \file Axis-aligned bounding boxes.
#include <limits>

#include "atracer/core/vec.h"

namespace atracer {

/// Axis-aligned box [lo, hi]. The default box is empty (lo = +inf, hi = -inf),
/// so that extending it by anything yields that thing.
struct BBox {
  Vec3 lo{std::numeric_limits<float>::infinity(), std::numeric_limits<float>::infinity(),
          std::numeric_limits<float>::infinity()};
  Vec3 hi{-std::numeric_limits<float>::infinity(), -std::numeric_limits<float>::infinity(),
          -std::numeric_limits<float>::infinity()};

  constexpr BBox() = default;
  constexpr BBox(Vec3 l, Vec3 h) : lo(l), hi(h) {}

  constexpr void extend(Vec3 p) { lo = min(lo, p); hi = max(hi, p); }
  constexpr void extend(const BBox& b) { lo = min(lo, b.lo); hi = max(hi, b.hi); }
  constexpr bool empty() const { return lo.x > hi.x || lo.y > hi.y || lo.z > hi.z; }
  constexpr Vec3 extent() const { return hi - lo; }
  constexpr Vec3 center() const { return (lo + hi) * 0.5f; }
  /// Half the surface area (the SAH only needs ratios); 0 for an empty box.
  constexpr float half_area() const {
    if (empty()) return 0.0f;
    const Vec3 e = extent();
    return e.x * e.y + e.y * e.z + e.z * e.x;
  }
  constexpr bool contains(const BBox& b) const {
    return lo.x <= b.lo.x && lo.y <= b.lo.y && lo.z <= b.lo.z && hi.x >= b.hi.x && hi.y >= b.hi.y &&
           hi.z >= b.hi.z;
  }
  constexpr bool contains(Vec3 p) const {
    return lo.x <= p.x && lo.y <= p.y && lo.z <= p.z && hi.x >= p.x && hi.y >= p.y && hi.z >= p.z;
  }
  friend constexpr bool operator==(const BBox&, const BBox&) = default;
};

constexpr BBox merge(BBox a, const BBox& b) { a.extend(b); return a; }

}  // namespace atracer
