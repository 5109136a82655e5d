// The Embree device and ray conversions both back ends share (embree_device.h).
#include "atracer/accel/embree/embree_device.h"

#include <algorithm>

#include "atracer/util/error.h"
#include "atracer/util/memory.h"

namespace atracer::embree_detail {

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

Device::~Device() {
  if (device) rtcReleaseDevice(device);
}

void Device::open(unsigned threads) {
  if (device) rtcReleaseDevice(device);
  device = nullptr;
  device_threads = threads;
  const std::string cfg = "threads=" + std::to_string(threads);
  device = rtcNewDevice(cfg.c_str());
  if (!device) throw Error(std::string("embree: cannot create a device (") + error_name(rtcGetDeviceError(nullptr)) + ")");
  rtcSetDeviceMemoryMonitorFunction(device, &Device::memory_monitor, this);
  rtcSetDeviceErrorFunction(device, &Device::error_callback, this);
}

bool Device::memory_monitor(void* user, ssize_t bytes, bool post) {
  Device& m = *static_cast<Device*>(user);
  // Refused before it happens: not counted, and Embree cancels the call with RTC_ERROR_OUT_OF_MEMORY.
  if (bytes > 0 && !post && m.bytes.load() + bytes > m.byte_limit.load()) {
    m.refused = true;
    return false;
  }
  m.bytes += bytes;
  return true;
}

void Device::error_callback(void* user, RTCError, const char* str) {
  Device& m = *static_cast<Device*>(user);
  const std::lock_guard<std::mutex> lock(m.error_mutex);
  if (m.error_message.empty() && str) m.error_message = str;
}

void Device::start(bool limit_memory) {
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

void Device::check(const std::string& what) {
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

RTCGeometry new_triangle_scene(RTCDevice device, EmbreeQuality quality, bool watertight, RTCScene& scene) {
  scene = rtcNewScene(device);
  const RTCBuildQuality q = build_quality(quality);
  rtcSetSceneBuildQuality(scene, q);
  rtcSetSceneFlags(scene, static_cast<RTCSceneFlags>((quality == EmbreeQuality::Low ? RTC_SCENE_FLAG_DYNAMIC : 0) |
                                                     (watertight ? RTC_SCENE_FLAG_ROBUST : 0)));
  RTCGeometry geometry = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_TRIANGLE);
  rtcSetGeometryBuildQuality(geometry, quality == EmbreeQuality::Low ? RTC_BUILD_QUALITY_REFIT : q);
  return geometry;
}

bool intersect1(RTCScene scene, Ray& ray, Hit& hit, float time) {
  if (!has_interval(ray) || !scene) return false;  // Embree would abort on Assertion ray.valid()
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  RTCRayHit rh;
  fill_ray(ray, rh.ray);
  rh.ray.time = time;
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
  rtcIntersect1(scene, &ctx, &rh);
  if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID || !usable_t(rh.ray.tfar, ray.tmax)) return false;
  ray.tmax = rh.ray.tfar;
  hit = {rh.ray.tfar, rh.hit.primID, rh.hit.u, rh.hit.v};
  return true;
}

bool occluded1(RTCScene scene, const Ray& ray, float time) {
  if (!has_interval(ray) || !scene) return false;
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  RTCRay r;
  fill_ray(ray, r);
  r.time = time;
  rtcOccluded1(scene, &ctx, &r);
  return r.tfar < 0.0f;  // Embree sets tfar = -inf on a hit
}

void fill_ray(const Ray& ray, RTCRay& r) {
  r.org_x = ray.org.x; r.org_y = ray.org.y; r.org_z = ray.org.z;
  r.dir_x = ftz(ray.dir.x); r.dir_y = ftz(ray.dir.y); r.dir_z = ftz(ray.dir.z);
  r.tnear = ray.tmin; r.tfar = embree_tfar(ray);
  r.time = 0; r.mask = 0xffffffffu; r.id = 0; r.flags = 0;
}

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

}  // namespace atracer::embree_detail
