#include "atracer/accel/motion_accel.h"

#include <algorithm>

#include "atracer/accel/brute/brute_mb.h"
#include "atracer/accel/bvh8/bvh8_mb.h"
#ifdef ATRACER_HAVE_EMBREE
#include "atracer/accel/embree/embree_motion.h"
#endif
#include "atracer/util/error.h"
#include "atracer/util/parse.h"

namespace atracer {

void MotionAccel::intersect_batch_at(std::span<Ray> rays, std::span<const float> times, std::span<Hit> hits,
                                     TraversalStats* stats) const {
  ATRACER_CHECK(times.size() == rays.size() && hits.size() == rays.size(), "intersect_batch_at: one time and one hit a ray");
  for (std::size_t i = 0; i < rays.size(); ++i) intersect_at(rays[i], times[i], hits[i], stats);
}

void MotionAccel::occluded_batch_at(std::span<const Ray> rays, std::span<const float> times, std::span<std::uint8_t> out,
                                    TraversalStats* stats) const {
  ATRACER_CHECK(times.size() == rays.size() && out.size() == rays.size(), "occluded_batch_at: one time and one answer a ray");
  for (std::size_t i = 0; i < rays.size(); ++i) out[i] = occluded_at(rays[i], times[i], stats) ? 1 : 0;
}

void check_motion_views(const SceneView& open, const SceneView& close) {
  if (open.positions.size() != close.positions.size())
    throw Error("motion blur: the shutter's close has " + std::to_string(close.positions.size()) + " vertices, its open " +
                std::to_string(open.positions.size()));
  if (open.indices.size() != close.indices.size() ||
      (open.indices.data() != close.indices.data() && !std::equal(open.indices.begin(), open.indices.end(), close.indices.begin())))
    throw Error("motion blur: the shutter's open and close have different triangles");
}

std::vector<std::string> motion_accel_names() {
  std::vector<std::string> names = {"brute", "bvh8"};
#ifdef ATRACER_HAVE_EMBREE
  for (const char* n : {"embree", "embree-low", "embree-high"}) names.emplace_back(n);
#endif
  return names;
}

std::unique_ptr<MotionAccel> make_motion_accel(const std::string& name) {
  if (name == "brute") return std::make_unique<BruteMb>();
  if (name == "bvh8") return std::make_unique<Bvh8Mb>();
#ifdef ATRACER_HAVE_EMBREE
  if (name == "embree") return std::make_unique<EmbreeMotion>(EmbreeQuality::Medium);
  if (name == "embree-low") return std::make_unique<EmbreeMotion>(EmbreeQuality::Low);
  if (name == "embree-high") return std::make_unique<EmbreeMotion>(EmbreeQuality::High);
#endif
#ifndef ATRACER_HAVE_EMBREE
  if (name.rfind("embree", 0) == 0)
    throw Error("structure '" + name + "' is unavailable: this build has no Embree (install libembree-dev and rebuild)");
#endif
  std::string known;
  for (const auto& n : motion_accel_names()) known += (known.empty() ? "" : ", ") + n;
  throw Error("structure " + quote_token(name) + " has no motion blur (--shutter); the structures that do: " + known);
}

}  // namespace atracer
