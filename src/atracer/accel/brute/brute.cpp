#include "atracer/accel/brute/brute.h"

#include <numeric>

#include "atracer/accel/common/tree_check.h"
#include "atracer/util/blob.h"
#include "atracer/util/error.h"

namespace atracer {

void BruteForce::build(const SceneView& scene, const BuildConfig& config) {
  take_config(config);
  config.validate();
  count_ = scene.triangle_count();
  std::vector<std::uint32_t> ids(count_);
  std::iota(ids.begin(), ids.end(), 0u);
  tris_.clear(config.watertight);
  tris_.reserve(count_, 1);
  BBox unused;
  if (count_) tris_.add_leaf(scene, ids.data(), static_cast<std::uint32_t>(count_), unused);
  sah_cost_ = static_cast<double>(cost_intersect_) * static_cast<double>(count_);  // one leaf: never changes
}

void BruteForce::refit(const SceneView& scene) {
  ATRACER_CHECK(scene.triangle_count() == count_, "refit needs the topology of the last build");
  if (count_) tris_.refit(scene, threads_);
}

bool BruteForce::intersect(Ray& ray, Hit& hit, TraversalStats* stats) const {
  ATRACER_COUNT(stats, rays, 1);
  ATRACER_COUNT(stats, tris_tested, count_);
  if (!count_) return false;
  const auto n = static_cast<std::uint32_t>(tris_.pack_count());
  if (watertight_) return tris_.intersect(0, n, ShearedLanes<kPackWidth>(ray), ray, hit);
  return tris_.intersect(0, n, RayLanes<kPackWidth>(ray), ray, hit);
}

bool BruteForce::occluded(const Ray& ray, TraversalStats* stats) const {
  ATRACER_COUNT(stats, rays, 1);
  ATRACER_COUNT(stats, tris_tested, count_);
  if (!count_) return false;
  const auto n = static_cast<std::uint32_t>(tris_.pack_count());
  if (watertight_) return tris_.occluded(0, n, ShearedLanes<kPackWidth>(ray), ray);
  return tris_.occluded(0, n, RayLanes<kPackWidth>(ray), ray);
}

void BruteForce::save(BlobWriter& out) const { tris_.save(out); }

void BruteForce::load(BlobReader& in, const BuildConfig& config, const SceneView& view) {
  const auto triangles = static_cast<std::uint32_t>(view.triangle_count());
  take_config(config);
  tris_.load(in, view, config.watertight);
  count_ = triangles;
  if (tris_.pack_count() != PackedTriangles<kPackWidth>::packs_for(triangles))
    throw in.corrupt("brute force holds " + std::to_string(tris_.pack_count()) + " packs for " + std::to_string(triangles) + " triangles");
  // The packs as one leaf: each triangle exactly once, as the build puts them.
  LeafCheck<kPackWidth> leaves(in, tris_, triangles, TriangleRefs::once);
  leaves.leaf(0, tris_.pack_count());
  leaves.finish(triangles ? 1 : 0, /*empty_leaves_count=*/false);
}

MemoryStats BruteForce::memory() const { return {0, tris_.ref_bytes(), tris_.triangle_bytes()}; }

std::string BruteForce::describe() const {
  return "brute force: " + std::to_string(count_) + " triangles in packs of " + std::to_string(kPackWidth) + ", no nodes";
}

}  // namespace atracer
