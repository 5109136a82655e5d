#include "atracer/accel/embree/embree.h"

#include <embree3/rtcore.h>

#include <algorithm>
#include <cstring>

#include "atracer/accel/embree/embree_device.h"
#include "atracer/util/error.h"
#include "atracer/util/memory.h"

namespace atracer {

using namespace embree_detail;

struct EmbreeAccel::Impl : Device {
  RTCScene scene = nullptr;
  RTCGeometry geometry = nullptr;
  float* vertices = nullptr;
  std::size_t vertex_count = 0, triangle_count = 0;

  void release_scene() {
    if (scene) rtcReleaseScene(scene);
    scene = nullptr;
    geometry = nullptr;
  }
  ~Impl() { release_scene(); }
};

EmbreeAccel::EmbreeAccel(EmbreeQuality quality) : impl_(std::make_unique<Impl>()), quality_(quality) {}
EmbreeAccel::~EmbreeAccel() = default;

std::string EmbreeAccel::name() const {
  switch (quality_) {
    case EmbreeQuality::Low: return "embree-low";
    case EmbreeQuality::High: return "embree-high";
    default: return "embree";
  }
}

void EmbreeAccel::build(const SceneView& view, const BuildConfig& config) {
  take_config(config);
  config.validate();
  Impl& m = *impl_;
  if (!m.has_threads(config.threads)) {  // Embree takes its threads once, at rtcNewDevice
    m.release_scene();
    m.open(config.threads);
  }
  m.release_scene();
  m.start(true);
  m.geometry = new_triangle_scene(m.device, quality_, config.watertight, m.scene);
  m.vertex_count = view.positions.size();
  m.triangle_count = view.triangle_count();
  // Embree may read 16 bytes past a vertex: allocate one spare vertex.
  m.vertices = static_cast<float*>(rtcSetNewGeometryBuffer(m.geometry, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                                           3 * sizeof(float), m.vertex_count + 1));
  auto* idx = static_cast<unsigned*>(rtcSetNewGeometryBuffer(m.geometry, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                                             3 * sizeof(unsigned), m.triangle_count));
  if (!m.vertices || (!idx && m.triangle_count > 0)) {  // rtcSetNewGeometryBuffer returns null when it cannot allocate
    const RTCError e = rtcGetDeviceError(m.device);
    const std::size_t triangles = m.triangle_count;
    rtcReleaseGeometry(m.geometry);
    m.release_scene();
    m.vertex_count = m.triangle_count = 0;
    throw Error("embree: cannot allocate the geometry buffers for " + std::to_string(triangles) +
                " triangles: out of memory (" + error_name(e) + "; MemAvailable, ulimit -v, $ATRACER_MEMORY_LIMIT)");
  }
  // An empty scene has empty spans whose data() may be null: memcpy must not see them (UBSan).
  if (m.vertex_count > 0) std::memcpy(m.vertices, view.positions.data(), m.vertex_count * sizeof(Vec3));
  if (idx && !view.indices.empty()) std::memcpy(idx, view.indices.data(), view.indices.size() * sizeof(unsigned));
  rtcCommitGeometry(m.geometry);
  rtcAttachGeometry(m.scene, m.geometry);
  rtcReleaseGeometry(m.geometry);
  rtcCommitScene(m.scene);
  try {
    m.check("the build of " + std::to_string(m.triangle_count) + " triangles");
  } catch (...) {
    m.release_scene();  // a failed commit leaves a scene no ray may trace
    m.vertex_count = m.triangle_count = 0;
    throw;
  }
}

void EmbreeAccel::refit(const SceneView& view) {
  Impl& m = *impl_;
  ATRACER_CHECK(m.scene && view.positions.size() == m.vertex_count, "refit needs the topology of the last build");
  if (m.vertex_count > 0) std::memcpy(m.vertices, view.positions.data(), m.vertex_count * sizeof(Vec3));
  m.start(true);
  rtcUpdateGeometryBuffer(m.geometry, RTC_BUFFER_TYPE_VERTEX, 0);
  rtcCommitGeometry(m.geometry);
  rtcCommitScene(m.scene);
  try {
    m.check("the refit of " + std::to_string(m.triangle_count) + " triangles");
  } catch (...) {
    m.release_scene();
    m.vertex_count = m.triangle_count = 0;
    throw;
  }
}

bool EmbreeAccel::intersect(Ray& ray, Hit& hit, TraversalStats* stats) const {
  ATRACER_COUNT(stats, rays, 1);
  return intersect1(impl_->scene, ray, hit);
}

bool EmbreeAccel::occluded(const Ray& ray, TraversalStats* stats) const {
  ATRACER_COUNT(stats, rays, 1);
  return occluded1(impl_->scene, ray);
}

void EmbreeAccel::intersect_batch(std::span<Ray> rays, std::span<Hit> hits, TraversalStats* stats) const {
  if (!impl_->scene) {
    ATRACER_COUNT(stats, rays, rays.size());
    return;
  }
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  for (std::size_t base = 0; base < rays.size(); base += 16) {
    alignas(64) RTCRayHit16 rh;
    alignas(64) int valid[16];
    fill_packet(rays, base, rh.ray, valid);
    for (int k = 0; k < 16; ++k) {
      rh.hit.geomID[k] = RTC_INVALID_GEOMETRY_ID;
      rh.hit.instID[0][k] = RTC_INVALID_GEOMETRY_ID;
    }
    rtcIntersect16(valid, impl_->scene, &ctx, &rh);
    for (int k = 0; k < 16 && base + k < rays.size(); ++k) {
      ATRACER_COUNT(stats, rays, 1);
      if (rh.hit.geomID[k] == RTC_INVALID_GEOMETRY_ID || !usable_t(rh.ray.tfar[k], rays[base + k].tmax)) continue;
      rays[base + k].tmax = rh.ray.tfar[k];
      hits[base + k] = {rh.ray.tfar[k], rh.hit.primID[k], rh.hit.u[k], rh.hit.v[k]};
    }
  }
}

void EmbreeAccel::occluded_batch(std::span<const Ray> rays, std::span<std::uint8_t> out, TraversalStats* stats) const {
  if (!impl_->scene) {
    ATRACER_COUNT(stats, rays, rays.size());
    std::fill(out.begin(), out.begin() + static_cast<std::ptrdiff_t>(rays.size()), std::uint8_t{0});
    return;
  }
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  for (std::size_t base = 0; base < rays.size(); base += 16) {
    alignas(64) RTCRay16 r16;
    alignas(64) int valid[16];
    fill_packet(rays, base, r16, valid);
    rtcOccluded16(valid, impl_->scene, &ctx, &r16);
    for (int k = 0; k < 16 && base + k < rays.size(); ++k) {
      ATRACER_COUNT(stats, rays, 1);
      out[base + k] = valid[k] && r16.tfar[k] < 0.0f ? 1 : 0;  // Embree sets tfar = -inf on a hit
    }
  }
}

MemoryStats EmbreeAccel::memory() const {
  // Embree reports all its allocations together (nodes, primitive copies, buffers).
  return {static_cast<std::size_t>(std::max<std::ptrdiff_t>(0, impl_->bytes.load())), 0, 0};
}

std::string EmbreeAccel::describe() const {
  static constexpr const char* kVersion = RTC_VERSION_STRING;
  return name() + ": Intel Embree " + kVersion + " (" + std::to_string(impl_->triangle_count) + " triangles)";
}

}  // namespace atracer
