#include "atracer/accel/embree/embree.h"

#include <embree3/rtcore.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <limits>
#include <mutex>

#include "atracer/util/error.h"
#include "atracer/util/memory.h"

namespace atracer {

namespace {
const char* error_name(RTCError e) {
  switch (e) {
    case RTC_ERROR_NONE: return "RTC_ERROR_NONE";
    case RTC_ERROR_UNKNOWN: return "RTC_ERROR_UNKNOWN";
    case RTC_ERROR_INVALID_ARGUMENT: return "RTC_ERROR_INVALID_ARGUMENT";
    case RTC_ERROR_INVALID_OPERATION: return "RTC_ERROR_INVALID_OPERATION";
    case RTC_ERROR_OUT_OF_MEMORY: return "RTC_ERROR_OUT_OF_MEMORY";
    case RTC_ERROR_UNSUPPORTED_CPU: return "RTC_ERROR_UNSUPPORTED_CPU";
    case RTC_ERROR_CANCELLED: return "RTC_ERROR_CANCELLED";
  }
  return "an unknown RTCError";
}
}  // namespace

struct EmbreeAccel::Impl {
  RTCDevice device = nullptr;
  unsigned device_threads = 0;  ///< The device's thread count, fixed when it is made.
  RTCScene scene = nullptr;
  RTCGeometry geometry = nullptr;
  float* vertices = nullptr;
  std::size_t vertex_count = 0, triangle_count = 0;
  std::atomic<std::ptrdiff_t> bytes{0};
  /// memory_monitor refuses allocations past this total: what the device held
  /// at the start() of the build or refit plus available_memory() then; `refused` says it did.
  std::atomic<std::ptrdiff_t> byte_limit{std::numeric_limits<std::ptrdiff_t>::max()};
  std::atomic<bool> refused{false};
  std::uint64_t budget = 0;  ///< available_memory() at that start.
  std::mutex error_mutex;
  std::string error_message;  ///< The first message of Embree's error callback since start().

  static bool memory_monitor(void* user, ssize_t bytes, bool post) {
    Impl& m = *static_cast<Impl*>(user);
    // Refused before it happens: not counted, and Embree cancels the call with RTC_ERROR_OUT_OF_MEMORY.
    if (bytes > 0 && !post && m.bytes.load() + bytes > m.byte_limit.load()) {
      m.refused = true;
      return false;
    }
    m.bytes += bytes;
    return true;
  }
  static void error_callback(void* user, RTCError, const char* str) {
    Impl& m = *static_cast<Impl*>(user);
    const std::lock_guard<std::mutex> lock(m.error_mutex);
    if (m.error_message.empty() && str) m.error_message = str;
  }
  /// Before a build or refit: no stale error, and the memory it may take.
  void start(bool limit_memory) {
    if (device) (void)rtcGetDeviceError(device);
    {
      const std::lock_guard<std::mutex> lock(error_mutex);
      error_message.clear();
    }
    refused = false;
    budget = limit_memory ? available_memory() : std::numeric_limits<std::uint64_t>::max();
    const std::ptrdiff_t held = std::max<std::ptrdiff_t>(0, bytes.load());
    const auto cap = static_cast<std::uint64_t>(std::numeric_limits<std::ptrdiff_t>::max() - held);
    byte_limit = held + static_cast<std::ptrdiff_t>(std::min(budget, cap));
  }
  /// Throws when the device holds an error: "embree: WHAT ran out of memory
  /// (RTC_ERROR_OUT_OF_MEMORY): ..." or "embree: WHAT failed (CODE: Embree's message)".
  void check(const std::string& what) {
    const RTCError e = rtcGetDeviceError(device);
    if (e == RTC_ERROR_NONE) return;
    std::string message;
    {
      const std::lock_guard<std::mutex> lock(error_mutex);
      message = error_message;
    }
    if (e == RTC_ERROR_OUT_OF_MEMORY || refused)
      throw Error("embree: " + what + " ran out of memory (" + error_name(e) + ")" +
                  (refused ? ": it needed more than the " + format_bytes(budget) + " available" : std::string()) +
                  " (MemAvailable, ulimit -v, $ATRACER_MEMORY_LIMIT)");
    throw Error("embree: " + what + " failed (" + error_name(e) + (message.empty() ? "" : ": " + message) + ")");
  }
  void release_scene() {
    if (scene) rtcReleaseScene(scene);
    scene = nullptr;
    geometry = nullptr;
  }
  ~Impl() {
    release_scene();
    if (device) rtcReleaseDevice(device);
  }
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
  if (m.device && m.device_threads != config.threads) {  // Embree takes its threads once, at rtcNewDevice
    m.release_scene();
    rtcReleaseDevice(m.device);
    m.device = nullptr;
  }
  if (!m.device) {
    m.device_threads = config.threads;
    const std::string cfg = "threads=" + std::to_string(config.threads);
    m.device = rtcNewDevice(cfg.c_str());
    if (!m.device) throw Error(std::string("embree: cannot create a device (") + error_name(rtcGetDeviceError(nullptr)) + ")");
    rtcSetDeviceMemoryMonitorFunction(m.device, &Impl::memory_monitor, &m);
    rtcSetDeviceErrorFunction(m.device, &Impl::error_callback, &m);
  }
  m.release_scene();
  m.start(true);
  m.scene = rtcNewScene(m.device);
  const RTCBuildQuality q = quality_ == EmbreeQuality::Low ? RTC_BUILD_QUALITY_LOW
                            : quality_ == EmbreeQuality::High ? RTC_BUILD_QUALITY_HIGH
                                                              : RTC_BUILD_QUALITY_MEDIUM;
  rtcSetSceneBuildQuality(m.scene, q);
  // --watertight: Embree's robust mode (its own watertight triangle test and conservative traversal).
  rtcSetSceneFlags(m.scene, static_cast<RTCSceneFlags>((quality_ == EmbreeQuality::Low ? RTC_SCENE_FLAG_DYNAMIC : 0) |
                                                       (config.watertight ? RTC_SCENE_FLAG_ROBUST : 0)));
  m.geometry = rtcNewGeometry(m.device, RTC_GEOMETRY_TYPE_TRIANGLE);
  rtcSetGeometryBuildQuality(m.geometry, quality_ == EmbreeQuality::Low ? RTC_BUILD_QUALITY_REFIT : q);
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

namespace {
/// A subnormal direction component as 0: Embree's reciprocal of a subnormal gave NaN
/// hits where every other structure (and Embree itself, for an exact 0) misses.
float ftz(float x) { return std::fabs(x) < std::numeric_limits<float>::min() ? 0.0f : x; }

/// Whether Embree is asked about the ray at all: every structure answers a
/// miss where the interval (tmin, tmax) is empty (Embree might report t = tmin).
bool has_interval(const Ray& r) { return ray_is_traceable(r) && r.tmin < r.tmax; }

/// The tfar Embree gets: the float below tmax. Embree accepts t <= tfar, every
/// other structure t < tmax; and for tmax = inf Embree reported hits at t = inf
/// (a huge triangle), which no other structure gives and no shading can use.
float embree_tfar(const Ray& r) { return std::nextafter(r.tmax, 0.0f); }

/// A hit Embree reports is one only with a finite t below the ray's tmax
/// (tfar excludes the rest, this keeps a rounding or overflow out too).
bool usable_t(float t, float tmax) { return std::isfinite(t) && t < tmax; }

/// Lanes of a 16-ray packet from rays[base, base + 16) (past the end: ray
/// `base` again, invalid), and each lane's valid flag (-1: trace it).
void fill_packet(std::span<const Ray> rays, std::size_t base, RTCRay16& r16, int* valid) {
  for (int k = 0; k < 16; ++k) {
    const std::size_t i = base + k;
    const Ray& r = rays[i < rays.size() ? i : base];
    valid[k] = i < rays.size() && has_interval(r) ? -1 : 0;
    r16.org_x[k] = r.org.x; r16.org_y[k] = r.org.y; r16.org_z[k] = r.org.z;
    r16.dir_x[k] = ftz(r.dir.x); r16.dir_y[k] = ftz(r.dir.y); r16.dir_z[k] = ftz(r.dir.z);
    r16.tnear[k] = r.tmin; r16.tfar[k] = embree_tfar(r);
    r16.time[k] = 0; r16.mask[k] = 0xffffffffu; r16.id[k] = 0; r16.flags[k] = 0;
  }
}
}  // namespace

bool EmbreeAccel::intersect(Ray& ray, Hit& hit, TraversalStats* stats) const {
  ATRACER_COUNT(stats, rays, 1);
  if (!has_interval(ray) || !impl_->scene) return false;  // Embree would abort on Assertion ray.valid()
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  RTCRayHit rh;
  rh.ray.org_x = ray.org.x; rh.ray.org_y = ray.org.y; rh.ray.org_z = ray.org.z;
  rh.ray.dir_x = ftz(ray.dir.x); rh.ray.dir_y = ftz(ray.dir.y); rh.ray.dir_z = ftz(ray.dir.z);
  rh.ray.tnear = ray.tmin; rh.ray.tfar = embree_tfar(ray);
  rh.ray.time = 0; rh.ray.mask = 0xffffffffu; rh.ray.id = 0; rh.ray.flags = 0;
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
  rtcIntersect1(impl_->scene, &ctx, &rh);
  if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID || !usable_t(rh.ray.tfar, ray.tmax)) return false;
  ray.tmax = rh.ray.tfar;
  hit = {rh.ray.tfar, rh.hit.primID, rh.hit.u, rh.hit.v};
  return true;
}

bool EmbreeAccel::occluded(const Ray& ray, TraversalStats* stats) const {
  ATRACER_COUNT(stats, rays, 1);
  if (!has_interval(ray) || !impl_->scene) return false;
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  RTCRay r;
  r.org_x = ray.org.x; r.org_y = ray.org.y; r.org_z = ray.org.z;
  r.dir_x = ftz(ray.dir.x); r.dir_y = ftz(ray.dir.y); r.dir_z = ftz(ray.dir.z);
  r.tnear = ray.tmin; r.tfar = embree_tfar(ray);
  r.time = 0; r.mask = 0xffffffffu; r.id = 0; r.flags = 0;
  rtcOccluded1(impl_->scene, &ctx, &r);
  return r.tfar < 0.0f;  // Embree sets tfar = -inf on a hit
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
