#pragma once
/// \file Embree's own two levels over a scene's instances (issue 44), for
/// like-with-like comparisons with InstancedAccel: a scene (RTCScene) per
/// mesh and a top scene of RTC_GEOMETRY_TYPE_INSTANCE geometries under
/// RTC_SCENE_FLAG_DYNAMIC, whose transforms (rtcSetGeometryTransform) are
/// set every frame and committed with the top (Embree's two-level builder).
///   - build(view): every mesh's scene built (a static one once while the
///     settings stay the same), the top committed for view.frame;
///   - refit(view): each deforming mesh's vertices updated and its scene
///     committed (a refit for embree-low, RTC_BUILD_QUALITY_REFIT; a
///     rebuild otherwise, as Embree does), the top committed.
/// Hits answer with the soup's triangle numbers (the instance's
/// first_triangle + Embree's primID), as InstancedAccel's.
#include <memory>
#include <vector>

#include "atracer/accel/embree/embree.h"
#include "atracer/accel/two_level/two_level_accel.h"
#include "atracer/scene/instancing.h"

namespace atracer {

class EmbreeInstancedAccel final : public Accel, public TwoLevelAccel {
 public:
  EmbreeInstancedAccel(std::shared_ptr<const Instancing> instancing, EmbreeQuality quality);
  ~EmbreeInstancedAccel() override;
  std::string name() const override;
  void build(const SceneView& scene, const BuildConfig& config) override;
  bool supports_refit() const override { return true; }
  void refit(const SceneView& scene) override;
  bool intersect(Ray& ray, Hit& hit, TraversalStats* stats) const override;
  bool occluded(const Ray& ray, TraversalStats* stats) const override;
  /// Packets of 16 through rtcIntersect16 / rtcOccluded16.
  void intersect_batch(std::span<Ray> rays, std::span<Hit> hits, TraversalStats* stats) const override;
  void occluded_batch(std::span<const Ray> rays, std::span<std::uint8_t> occluded, TraversalStats* stats) const override;
  MemoryStats memory() const override;
  std::size_t node_count() const override { return 0; }
  std::string describe() const override;
  std::uint32_t instance_of(std::uint32_t triangle) const override;
  std::pair<std::size_t, std::size_t> take_mesh_counts() override {
    const std::pair<std::size_t, std::size_t> c{built_, refitted_};
    built_ = refitted_ = 0;
    return c;
  }

 private:
  struct Impl;
  void place(std::size_t frame);
  std::size_t frame_of(const SceneView& view) const;

  std::unique_ptr<Impl> impl_;
  std::shared_ptr<const Instancing> inst_;
  EmbreeQuality quality_;
  InstanceOwners owners_;
  std::size_t built_ = 0, refitted_ = 0;
};

}  // namespace atracer
