#pragma once
/// \file The motion-blur reference: every triangle tested at the ray's time,
/// its corners lerped from the shutter's open to its close (MotionLeaves, the
/// same lerp and pack test as bvh8's motion blur).
#include "atracer/accel/brute/brute.h"
#include "atracer/accel/common/packed_triangles.h"
#include "atracer/accel/motion_accel.h"

namespace atracer {

class BruteMb final : public MotionAccel {
 public:
  static constexpr int kPackWidth = BruteForce::kPackWidth;
  std::string name() const override { return "brute"; }
  void build_motion(const SceneView& open, const SceneView& close, const BuildConfig& config) override;
  void refit_motion(const SceneView& open, const SceneView& close) override;
  bool intersect_at(Ray& ray, float time, Hit& hit, TraversalStats* stats) const override;
  bool occluded_at(const Ray& ray, float time, TraversalStats* stats) const override;
  MemoryStats memory() const override { return {0, open_.ref_bytes(), open_.triangle_bytes() + close_.triangle_bytes()}; }
  std::size_t node_count() const override { return 0; }
  std::string describe() const override;

 private:
  PackedTriangles<kPackWidth> open_, close_;
  std::size_t count_ = 0;
};

}  // namespace atracer
