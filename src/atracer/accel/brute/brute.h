#pragma once
/// \file The reference: tests every triangle. Every structure is checked against it.
#include <vector>

#include "atracer/accel/accel.h"

namespace atracer {

class BruteForce final : public Accel {
 public:
  std::string name() const override { return "brute"; }
  void build(const SceneView& scene, const BuildConfig& config) override;
  void refit(const SceneView& scene) override;
  bool intersect(Ray& ray, Hit& hit, TraversalStats* stats) const override;
  bool occluded(const Ray& ray, TraversalStats* stats) const override;
  MemoryStats memory() const override;
  std::size_t node_count() const override { return 0; }
  std::string describe() const override;

 private:
  std::vector<Triangle> tris_;
};

}  // namespace atracer
