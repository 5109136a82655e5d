#pragma once
/// \file What both Embree back ends share (embree.cpp, the soup;
/// embree_instanced.cpp, two levels): the device with its memory monitor and
/// error callback, the checks after a build, and the ray conversions. Internal.
#include <embree3/rtcore.h>

#include <atomic>
#include <cmath>
#include <cstdint>
#include <limits>
#include <mutex>
#include <span>
#include <string>

#include "atracer/accel/embree/embree.h"
#include "atracer/core/ray.h"

namespace atracer::embree_detail {

const char* error_name(RTCError e);

/// An Embree device with atracer's memory limit and error reporting.
struct Device {
  RTCDevice device = nullptr;
  unsigned device_threads = 0;  ///< The device's thread count, fixed when it is made.
  std::atomic<std::ptrdiff_t> bytes{0};
  /// memory_monitor refuses allocations past this total: what the device held
  /// at the start() of the build or refit plus available_memory() then; `refused` says it did.
  std::atomic<std::ptrdiff_t> byte_limit{std::numeric_limits<std::ptrdiff_t>::max()};
  std::atomic<bool> refused{false};
  std::uint64_t budget = 0;  ///< available_memory() at that start.
  std::mutex error_mutex;
  std::string error_message;  ///< The first message of Embree's error callback since start().

  Device() = default;
  Device(const Device&) = delete;
  Device& operator=(const Device&) = delete;
  ~Device();
  /// Whether the device exists with `threads` threads (Embree takes them once,
  /// at rtcNewDevice); otherwise the caller releases its scenes, then calls open().
  bool has_threads(unsigned threads) const { return device && device_threads == threads; }
  /// Releases any device, then makes one with `threads`. Throws Error.
  void open(unsigned threads);
  /// Before a build or refit: no stale error, and the memory it may take.
  void start(bool limit_memory);
  /// Throws when the device holds an error: "embree: WHAT ran out of memory
  /// (RTC_ERROR_OUT_OF_MEMORY): ..." or "embree: WHAT failed (CODE: Embree's message)".
  void check(const std::string& what);

  static bool memory_monitor(void* user, ssize_t bytes, bool post);
  static void error_callback(void* user, RTCError, const char* str);
};

inline RTCBuildQuality build_quality(EmbreeQuality q) {
  return q == EmbreeQuality::Low ? RTC_BUILD_QUALITY_LOW : q == EmbreeQuality::High ? RTC_BUILD_QUALITY_HIGH : RTC_BUILD_QUALITY_MEDIUM;
}

/// A subnormal direction component as 0: Embree's reciprocal of a subnormal gave NaN
/// hits where every other structure (and Embree itself, for an exact 0) misses.
inline float ftz(float x) { return std::fabs(x) < std::numeric_limits<float>::min() ? 0.0f : x; }

/// Whether Embree is asked about the ray at all: every structure answers a
/// miss where the interval (tmin, tmax) is empty (Embree might report t = tmin).
inline bool has_interval(const Ray& r) { return ray_is_traceable(r) && r.tmin < r.tmax; }

/// The tfar Embree gets: the float below tmax. Embree accepts t <= tfar, every
/// other structure t < tmax; and for tmax = inf Embree reported hits at t = inf
/// (a huge triangle), which no other structure gives and no shading can use.
inline float embree_tfar(const Ray& r) { return std::nextafter(r.tmax, 0.0f); }

/// A hit Embree reports is one only with a finite t below the ray's tmax
/// (tfar excludes the rest, this keeps a rounding or overflow out too).
inline bool usable_t(float t, float tmax) { return std::isfinite(t) && t < tmax; }

/// Embree's single ray for `ray`.
void fill_ray(const Ray& ray, RTCRay& r);

/// A new scene on `device` with one new triangle geometry (returned; the
/// caller fills, attaches and releases it) at `quality`: Low is dynamic and
/// marked for refit; --watertight (`watertight`) is Embree's robust mode (its
/// own watertight triangle test and conservative traversal). The soup's back
/// end and its motion blur's share it.
RTCGeometry new_triangle_scene(RTCDevice device, EmbreeQuality quality, bool watertight, RTCScene& scene);
/// Closest hit of one ray through rtcIntersect1 at `time` (motion blur; 0
/// otherwise), with the checks every structure's answer needs: a ray without
/// an interval or a scene is a miss, a hit only a finite t below tmax.
bool intersect1(RTCScene scene, Ray& ray, Hit& hit, float time = 0.0f);
/// Any hit of one ray through rtcOccluded1 at `time`.
bool occluded1(RTCScene scene, const Ray& ray, float time = 0.0f);
/// Lanes of a 16-ray packet from rays[base, base + 16) (past the end: ray
/// `base` again, invalid), and each lane's valid flag (-1: trace it).
void fill_packet(std::span<const Ray> rays, std::size_t base, RTCRay16& r16, int* valid);

}  // namespace atracer::embree_detail
