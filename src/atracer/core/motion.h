#pragma once
/// \file Time within the shutter: where geometry is at a ray's time.
#include "atracer/core/vec.h"

namespace atracer {

/// A point that moves linearly from `open` (time 0) to `close` (time 1), at
/// `time`: open + (close - open) time. Every motion-blur structure, its
/// triangle tests and the reference mesh at a time (the tests' brute force)
/// compute it with these roundings, so a triangle at time t is the same
/// floats in all of them. Time 0 gives `open` exactly, and so does every time
/// for a point that does not move (open (1 - t) + close t would not: 3 x 0.7
/// + 3 x 0.3 rounds to another float than 3); time 1 gives `close` to within
/// an ulp.
inline Vec3 lerp_point(const Vec3& open, const Vec3& close, float time) {
  return {open.x + (close.x - open.x) * time, open.y + (close.y - open.y) * time, open.z + (close.z - open.z) * time};
}

}  // namespace atracer
