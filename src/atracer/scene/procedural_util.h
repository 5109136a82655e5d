#pragma once
/// \file What the procedural scenes (procedural.cpp) and the procedural
/// animations of loaded meshes (procedural_animate.cpp) share: frames
/// computed by a function, a rotation, a random direction. Internal.
#include <cmath>
#include <cstddef>
#include <functional>
#include <numbers>
#include <utility>
#include <vector>

#include "atracer/core/vec.h"
#include "atracer/scene/scene.h"
#include "atracer/util/rng.h"

namespace atracer::procedural {

inline constexpr float kPi = std::numbers::pi_v<float>;
inline constexpr float kTwoPi = 2 * kPi;

/// Frames computed on demand by a function of (frame, out), and optionally
/// `normal_count` normals by another.
class FunctionFrames final : public FrameSource {
 public:
  using Fn = std::function<void(std::size_t, std::vector<Vec3>&)>;
  FunctionFrames(std::size_t n, Fn fn, std::size_t normal_count = 0, Fn normals = {})
      : n_(n), fn_(std::move(fn)), normal_count_(normal_count), normals_(std::move(normals)) {}
  std::size_t frame_count() const override { return n_; }
  void positions(std::size_t frame, std::vector<Vec3>& out) const override { fn_(frame, out); }
  std::size_t normal_count() const override { return normal_count_; }
  void normals(std::size_t frame, std::vector<Vec3>& out) const override {
    if (normals_) normals_(frame, out);
    else out.clear();
  }

 private:
  std::size_t n_;
  Fn fn_;
  std::size_t normal_count_;
  Fn normals_;
};

/// Rotation of v about unit axis a by angle (Rodrigues).
inline Vec3 rotate(Vec3 v, Vec3 a, float angle) {
  const float c = std::cos(angle), s = std::sin(angle);
  return v * c + cross(a, v) * s + a * (dot(a, v) * (1 - c));
}

/// A random unit vector (rejection from the cube).
inline Vec3 random_unit(Rng& rng) {
  for (;;) {
    const Vec3 v{rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)};
    const float l2 = dot(v, v);
    if (l2 > 1e-4f && l2 <= 1.0f) return v / std::sqrt(l2);
  }
}

}  // namespace atracer::procedural
