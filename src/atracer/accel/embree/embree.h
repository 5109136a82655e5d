#pragma once
/// \file Intel Embree 3 behind the Accel interface, for side-by-side
/// measurements. Optional: compiled when libembree-dev is found.
#include <memory>

#include "atracer/accel/accel.h"

namespace atracer {

/// Embree's build quality: "high" (SAH with spatial splits), "medium", or
/// "low" (Morton; the only quality that can refit, see below).
enum class EmbreeQuality { Low, Medium, High };

/// Embree refits only a scene built with low quality and RTC_SCENE_FLAG_DYNAMIC
/// whose geometry is marked RTC_BUILD_QUALITY_REFIT; with any other setting a
/// "refit" silently rebuilds. So refit() here is a true refit only for
/// EmbreeQuality::Low and supports_refit() says so.
class EmbreeAccel final : public Accel {
 public:
  explicit EmbreeAccel(EmbreeQuality quality = EmbreeQuality::Medium);
  ~EmbreeAccel() override;
  std::string name() const override;
  void build(const SceneView& scene, const BuildConfig& config) override;
  bool supports_refit() const override { return quality_ == EmbreeQuality::Low; }
  void refit(const SceneView& scene) override;
  bool intersect(Ray& ray, Hit& hit, TraversalStats* stats) const override;
  bool occluded(const Ray& ray, TraversalStats* stats) const override;
  /// Uses rtcIntersect16 (16-wide packets) over the span.
  /// Packets of 16 through rtcIntersect16 / rtcOccluded16 (Embree's hybrid packet kernels).
  void intersect_batch(std::span<Ray> rays, std::span<Hit> hits, TraversalStats* stats) const override;
  void occluded_batch(std::span<const Ray> rays, std::span<std::uint8_t> occluded, TraversalStats* stats) const override;
  MemoryStats memory() const override;
  std::size_t node_count() const override { return 0; }
  std::string describe() const override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  EmbreeQuality quality_;
};

}  // namespace atracer
