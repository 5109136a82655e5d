#pragma once
/// \file The batch queries that Structure and Animation share (api/): every
/// ray checked first (ray_untraceable_reason: an Error naming the ray, never
/// a silent miss), then traced in chunks of 1024 on `threads` workers.
#include <cstdint>
#include <span>

#include "atracer/accel/motion_accel.h"

namespace atracer {

/// With `times` (one per ray, each in [0, 1]: an Error naming the ray
/// otherwise), `a` is a MotionAccel and ray i is traced at times[i].
void trace_intersect(const Accel& a, std::span<Ray> rays, std::span<Hit> hits, unsigned threads, std::span<const float> times = {});
void trace_occluded(const Accel& a, std::span<const Ray> rays, std::span<std::uint8_t> occluded, unsigned threads,
                    std::span<const float> times = {});
/// `threads`, checked against kMaxThreads, or `otherwise` when it is 0.
unsigned batch_threads(unsigned threads, unsigned otherwise, const char* what);
/// 0: every core (at most kMaxThreads); above kMaxThreads an Error naming `what`.
unsigned resolve_api_threads(unsigned threads, const char* what);

}  // namespace atracer
