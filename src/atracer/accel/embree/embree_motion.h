#pragma once
/// \file Embree's own motion blur behind MotionAccel, the baseline of the
/// motion-blur measurements: one triangle geometry of two time steps
/// (rtcSetGeometryTimeStepCount(2): the open view's positions in vertex
/// buffer 0, the close's in 1), traced with the ray's time. Embree lerps the
/// vertices itself, in its own roundings, so its t at a time agrees with the
/// reference's to rounding, not bit for bit.
#include <memory>

#include "atracer/accel/embree/embree.h"
#include "atracer/accel/motion_accel.h"

namespace atracer {

class EmbreeMotion final : public MotionAccel {
 public:
  explicit EmbreeMotion(EmbreeQuality quality = EmbreeQuality::Medium);
  ~EmbreeMotion() override;
  std::string name() const override;
  void build_motion(const SceneView& open, const SceneView& close, const BuildConfig& config) override;
  bool supports_refit() const override { return quality_ == EmbreeQuality::Low; }
  void refit_motion(const SceneView& open, const SceneView& close) override;
  bool intersect_at(Ray& ray, float time, Hit& hit, TraversalStats* stats) const override;
  bool occluded_at(const Ray& ray, float time, TraversalStats* stats) const override;
  MemoryStats memory() const override;
  std::size_t node_count() const override { return 0; }
  std::string describe() const override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  EmbreeQuality quality_;
};

}  // namespace atracer
