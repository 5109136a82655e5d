#pragma once
/// \file The reference: tests every triangle. Every structure is checked against it.
/// Triangles sit in SIMD packs of 16 with AVX-512, else 8 (the arithmetic is
/// the scalar test's, so answers are bit-identical to testing one by one; on
/// equal t the lowest triangle index wins, as in a sequential loop).
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/accel/common/packed_triangles.h"
#include "atracer/simd/simd.h"

namespace atracer {

class BruteForce final : public Accel {
 public:
  /// simd::kWideLanes: with 16 on AVX2 the pack test spilled and ran at 6.1 ns
  /// a triangle against 1.1 ns with 8 (kitchen and bunny, 400 random rays),
  /// which was most of the test suite's time.
  static constexpr int kPackWidth = simd::kWideLanes;
  std::string name() const override { return "brute"; }
  void build(const SceneView& scene, const BuildConfig& config) override;
  void refit(const SceneView& scene) override;
  bool intersect(Ray& ray, Hit& hit, TraversalStats* stats) const override;
  bool occluded(const Ray& ray, TraversalStats* stats) const override;
  MemoryStats memory() const override;
  std::size_t node_count() const override { return 0; }
  std::string describe() const override;
  bool supports_save() const override { return true; }
  void save(BlobWriter& out) const override;
  void load(BlobReader& in, const BuildConfig& config, const SceneView& view) override;

 private:
  PackedTriangles<kPackWidth> tris_;
  std::size_t count_ = 0;
};

}  // namespace atracer
