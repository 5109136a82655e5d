#include "atracer/accel/embree/embree_motion.h"

#include <embree3/rtcore.h>

#include <algorithm>
#include <cstring>

#include "atracer/accel/embree/embree_device.h"
#include "atracer/util/error.h"

namespace atracer {

using namespace embree_detail;

struct EmbreeMotion::Impl : Device {
  RTCScene scene = nullptr;
  RTCGeometry geometry = nullptr;
  float* vertices[2] = {nullptr, nullptr};
  std::size_t vertex_count = 0, triangle_count = 0;

  void release_scene() {
    if (scene) rtcReleaseScene(scene);
    scene = nullptr;
    geometry = nullptr;
    vertex_count = triangle_count = 0;
  }
  ~Impl() { release_scene(); }
  void copy_positions(const SceneView& open, const SceneView& close) {
    if (vertex_count == 0) return;  // empty spans' data() may be null (UBSan)
    std::memcpy(vertices[0], open.positions.data(), vertex_count * sizeof(Vec3));
    std::memcpy(vertices[1], close.positions.data(), vertex_count * sizeof(Vec3));
  }
  void commit(const std::string& what) {
    rtcCommitScene(scene);
    try {
      check(what);
    } catch (...) {
      release_scene();  // a failed commit leaves a scene no ray may trace
      throw;
    }
  }
};

EmbreeMotion::EmbreeMotion(EmbreeQuality quality) : impl_(std::make_unique<Impl>()), quality_(quality) {}
EmbreeMotion::~EmbreeMotion() = default;

std::string EmbreeMotion::name() const {
  switch (quality_) {
    case EmbreeQuality::Low: return "embree-low";
    case EmbreeQuality::High: return "embree-high";
    default: return "embree";
  }
}

void EmbreeMotion::build_motion(const SceneView& open, const SceneView& close, const BuildConfig& config) {
  check_motion_views(open, close);
  take_config(config);
  config.validate();
  Impl& m = *impl_;
  if (!m.has_threads(config.threads)) {
    m.release_scene();
    m.open(config.threads);
  }
  m.release_scene();
  m.start(true);
  m.geometry = new_triangle_scene(m.device, quality_, config.watertight, m.scene);
  rtcSetGeometryTimeStepCount(m.geometry, 2);
  m.vertex_count = open.positions.size();
  m.triangle_count = open.triangle_count();
  bool ok = true;
  for (unsigned slot = 0; slot < 2; ++slot) {
    // Embree may read 16 bytes past a vertex: one spare vertex.
    m.vertices[slot] = static_cast<float*>(rtcSetNewGeometryBuffer(m.geometry, RTC_BUFFER_TYPE_VERTEX, slot, RTC_FORMAT_FLOAT3,
                                                                   3 * sizeof(float), m.vertex_count + 1));
    ok = ok && m.vertices[slot];
  }
  auto* idx = static_cast<unsigned*>(rtcSetNewGeometryBuffer(m.geometry, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                                             3 * sizeof(unsigned), m.triangle_count));
  if (!ok || (!idx && m.triangle_count > 0)) {
    const RTCError e = rtcGetDeviceError(m.device);
    const std::size_t triangles = m.triangle_count;
    rtcReleaseGeometry(m.geometry);
    m.release_scene();
    throw Error("embree: cannot allocate the motion-blur geometry buffers for " + std::to_string(triangles) +
                " triangles: out of memory (" + error_name(e) + "; MemAvailable, ulimit -v, $ATRACER_MEMORY_LIMIT)");
  }
  m.copy_positions(open, close);
  if (idx && !open.indices.empty()) std::memcpy(idx, open.indices.data(), open.indices.size() * sizeof(unsigned));
  rtcCommitGeometry(m.geometry);
  rtcAttachGeometry(m.scene, m.geometry);
  rtcReleaseGeometry(m.geometry);
  m.commit("the motion-blur build of " + std::to_string(m.triangle_count) + " triangles");
}

void EmbreeMotion::refit_motion(const SceneView& open, const SceneView& close) {
  check_motion_views(open, close);
  Impl& m = *impl_;
  ATRACER_CHECK(m.scene && open.positions.size() == m.vertex_count && open.triangle_count() == m.triangle_count,
                "refit needs the topology of the last build");
  m.copy_positions(open, close);
  m.start(true);
  rtcUpdateGeometryBuffer(m.geometry, RTC_BUFFER_TYPE_VERTEX, 0);
  rtcUpdateGeometryBuffer(m.geometry, RTC_BUFFER_TYPE_VERTEX, 1);
  rtcCommitGeometry(m.geometry);
  m.commit("the motion-blur refit of " + std::to_string(m.triangle_count) + " triangles");
}

bool EmbreeMotion::intersect_at(Ray& ray, float time, Hit& hit, TraversalStats* stats) const {
  ATRACER_COUNT(stats, rays, 1);
  return intersect1(impl_->scene, ray, hit, time);
}

bool EmbreeMotion::occluded_at(const Ray& ray, float time, TraversalStats* stats) const {
  ATRACER_COUNT(stats, rays, 1);
  return occluded1(impl_->scene, ray, time);
}

MemoryStats EmbreeMotion::memory() const {
  return {static_cast<std::size_t>(std::max<std::ptrdiff_t>(0, impl_->bytes.load())), 0, 0};
}

std::string EmbreeMotion::describe() const {
  static constexpr const char* kVersion = RTC_VERSION_STRING;
  return name() + " with motion blur (two time steps): Intel Embree " + kVersion + " (" + std::to_string(impl_->triangle_count) +
         " triangles)";
}

}  // namespace atracer
