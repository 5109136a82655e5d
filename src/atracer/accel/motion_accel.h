#pragma once
/// \file Motion blur: a structure over geometry that moves linearly during
/// the shutter, from the positions of one view (the shutter's open, time 0)
/// to another's (its close, time 1) with the same triangles. Rays carry a
/// time in [0, 1]; the triangle a ray meets at time t has its corners at
/// lerp_point(open, close, t) (core/motion.h).
///
/// A MotionAccel is an Accel: the Accel calls trace at time 0 (the open
/// view), and build/refit with one view make a structure that does not move.
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/core/triangle.h"

namespace atracer {

class MotionAccel : public Accel {
 public:
  /// Builds for the triangles of `open` moving to the positions of `close`
  /// (the same indices; Error otherwise).
  virtual void build_motion(const SceneView& open, const SceneView& close, const BuildConfig& config) = 0;
  /// New positions at both ends, the topology of the last build (Error otherwise).
  virtual void refit_motion(const SceneView& open, const SceneView& close) = 0;
  /// Closest hit at `time` in [0, 1] (the callers check it); as Accel::intersect.
  virtual bool intersect_at(Ray& ray, float time, Hit& hit, TraversalStats* stats = nullptr) const = 0;
  /// Any hit at `time`.
  virtual bool occluded_at(const Ray& ray, float time, TraversalStats* stats = nullptr) const = 0;
  /// Batch forms: ray i at times[i]. The default loops.
  virtual void intersect_batch_at(std::span<Ray> rays, std::span<const float> times, std::span<Hit> hits,
                                  TraversalStats* stats = nullptr) const;
  virtual void occluded_batch_at(std::span<const Ray> rays, std::span<const float> times, std::span<std::uint8_t> occluded,
                                 TraversalStats* stats = nullptr) const;

  /// Where triangle `prim` (the number hits carry) is at `time`, for
  /// shading, where the structure moves it otherwise than lerping its
  /// views' corners (the two levels turn an instance on its arc): true and
  /// `out`; false (the default): the caller lerps the views' corners.
  virtual bool triangle_at(std::uint32_t prim, float time, Triangle& out) const {
    (void)prim, (void)time, (void)out;
    return false;
  }

  void build(const SceneView& scene, const BuildConfig& config) override { build_motion(scene, scene, config); }
  void refit(const SceneView& scene) override { refit_motion(scene, scene); }
  bool intersect(Ray& ray, Hit& hit, TraversalStats* stats = nullptr) const override { return intersect_at(ray, 0.0f, hit, stats); }
  bool occluded(const Ray& ray, TraversalStats* stats = nullptr) const override { return occluded_at(ray, 0.0f, stats); }
};

/// Throws Error unless `open` and `close` have the same triangles (index
/// arrays equal, the same vertex count): what build_motion and refit_motion check.
void check_motion_views(const SceneView& open, const SceneView& close);

/// Whether a ray time is one the structures answer: in [0, 1] (false for NaN).
inline bool time_in_shutter(float time) { return time >= 0.0f && time <= 1.0f; }

/// The motion-blur form of structure `name`: bvh8, brute, or with Embree
/// embree (embree-low, embree-high: its own motion blur at that quality).
/// Throws Error for any other, naming those.
std::unique_ptr<MotionAccel> make_motion_accel(const std::string& name);
/// The structures make_motion_accel makes.
std::vector<std::string> motion_accel_names();

}  // namespace atracer
