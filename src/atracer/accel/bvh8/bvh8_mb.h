#pragma once
/// \file bvh8 with motion blur (issue 47): one BVH8 built for the shutter's
/// open and refitted to its close, so that every node holds its children's
/// boxes at both ends (two node arrays of the same tree), and every leaf its
/// triangles' corners at both ends. A ray at time t tests each node's boxes
/// lerped to t, and each triangle with its corners lerped to t
/// (MotionLeaves). Linear motion keeps a lerped box around the lerped
/// triangles; the box test is widened as in watertight mode (16 ulps of the
/// scene's largest |coordinate - origin|) and by 8 ulps of the scene's
/// largest |coordinate| against the lerps' roundings.
#include "atracer/accel/bvh8/bvh8.h"
#include "atracer/accel/motion_accel.h"

namespace atracer {

class Bvh8Mb final : public MotionAccel {
 public:
  std::string name() const override { return "bvh8"; }
  void build_motion(const SceneView& open, const SceneView& close, const BuildConfig& config) override;
  void refit_motion(const SceneView& open, const SceneView& close) override;
  bool intersect_at(Ray& ray, float time, Hit& hit, TraversalStats* stats) const override;
  bool occluded_at(const Ray& ray, float time, TraversalStats* stats) const override;
  MemoryStats memory() const override;
  std::size_t node_count() const override { return open_.node_count(); }
  std::string describe() const override;

 private:
  template <bool AnyHit, bool Watertight>
  bool traverse(TraceRay<AnyHit>& ray, float time, Hit* hit, TraversalStats* stats) const;
  void finish_refit();

  Bvh8 open_, close_;  ///< The same tree: built for the open view, and its copy refitted to the close.
  BBox box_;           ///< Both ends' boxes: what the box test's widening is measured on.
  std::size_t triangles_ = 0;
  bool ready_ = false;     ///< Both ends built or refitted (a failed build or refit traces nothing).
  static constexpr float kLerpPadHalfUlps = 16.0f;
  float lerp_pad_ = 0.0f;  ///< What the box test widens by for the lerps' roundings (finish_refit).
};

}  // namespace atracer
