#include "atracer/accel/brute/brute_mb.h"

#include <numeric>
#include <vector>

#include "atracer/accel/common/motion_leaves.h"
#include "atracer/util/error.h"

namespace atracer {

void BruteMb::build_motion(const SceneView& open, const SceneView& close, const BuildConfig& config) {
  check_motion_views(open, close);
  take_config(config);
  config.validate();
  count_ = open.triangle_count();
  std::vector<std::uint32_t> ids(count_);
  std::iota(ids.begin(), ids.end(), 0u);
  auto fill = [&](PackedTriangles<kPackWidth>& tris, const SceneView& view) {
    BBox unused;
    tris.clear(/*corners=*/true);  // the corners are what is lerped
    tris.reserve(count_, 1);
    if (count_) tris.add_leaf(view, ids.data(), static_cast<std::uint32_t>(count_), unused);
  };
  fill(open_, open);
  fill(close_, close);
  sah_cost_ = static_cast<double>(cost_intersect_) * static_cast<double>(count_);
}

void BruteMb::refit_motion(const SceneView& open, const SceneView& close) {
  check_motion_views(open, close);
  ATRACER_CHECK(open.triangle_count() == count_, "refit needs the topology of the last build");
  if (!count_) return;
  open_.refit(open, threads_);
  close_.refit(close, threads_);
}

bool BruteMb::intersect_at(Ray& ray, float time, Hit& hit, TraversalStats* stats) const {
  ATRACER_COUNT(stats, rays, 1);
  ATRACER_COUNT(stats, tris_tested, count_);
  if (!count_) return false;
  const MotionLeaves<kPackWidth> tris(open_, close_, time, watertight_);
  const auto n = static_cast<std::uint32_t>(open_.pack_count());
  if (watertight_) return tris.intersect(0, n, ShearedLanes<kPackWidth>(ray), ray, hit);
  return tris.intersect(0, n, RayLanes<kPackWidth>(ray), ray, hit);
}

bool BruteMb::occluded_at(const Ray& ray, float time, TraversalStats* stats) const {
  ATRACER_COUNT(stats, rays, 1);
  ATRACER_COUNT(stats, tris_tested, count_);
  if (!count_) return false;
  const MotionLeaves<kPackWidth> tris(open_, close_, time, watertight_);
  const auto n = static_cast<std::uint32_t>(open_.pack_count());
  if (watertight_) return tris.occluded(0, n, ShearedLanes<kPackWidth>(ray), ray);
  return tris.occluded(0, n, RayLanes<kPackWidth>(ray), ray);
}

std::string BruteMb::describe() const {
  return "brute force with motion blur: " + std::to_string(count_) + " triangles at both ends of the shutter, in packs of " +
         std::to_string(kPackWidth);
}

}  // namespace atracer
