#include "atracer/accel/brute/brute.h"

#include "atracer/util/error.h"

namespace atracer {

void BruteForce::build(const SceneView& scene, const BuildConfig& config) {
  config.validate();
  tris_.resize(scene.triangle_count());
  refit(scene);
}

void BruteForce::refit(const SceneView& scene) {
  ATRACER_CHECK(scene.triangle_count() == tris_.size(), "refit needs the topology of the last build");
  for (std::size_t i = 0; i < tris_.size(); ++i) tris_[i] = scene.triangle(i);
}

bool BruteForce::intersect(Ray& ray, Hit& hit, TraversalStats* stats) const {
  ATRACER_COUNT(stats, rays, 1);
  ATRACER_COUNT(stats, tris_tested, tris_.size());
  bool found = false;
  for (std::size_t i = 0; i < tris_.size(); ++i) {
    const Triangle& t = tris_[i];
    float th, u, v;
    if (intersect_triangle(ray.org, ray.dir, ray.tmin, ray.tmax, t.p0, t.p1, t.p2, th, u, v)) {
      ray.tmax = th;
      hit = {th, static_cast<std::uint32_t>(i), u, v};
      found = true;
    }
  }
  return found;
}

bool BruteForce::occluded(const Ray& ray, TraversalStats* stats) const {
  ATRACER_COUNT(stats, rays, 1);
  for (std::size_t i = 0; i < tris_.size(); ++i) {
    const Triangle& t = tris_[i];
    float th, u, v;
    ATRACER_COUNT(stats, tris_tested, 1);
    if (intersect_triangle(ray.org, ray.dir, ray.tmin, ray.tmax, t.p0, t.p1, t.p2, th, u, v)) return true;
  }
  return false;
}

MemoryStats BruteForce::memory() const { return {0, 0, tris_.size() * sizeof(Triangle)}; }

std::string BruteForce::describe() const {
  return "brute force: " + std::to_string(tris_.size()) + " triangles, no nodes";
}

}  // namespace atracer
