#pragma once
/// \file The bin of a coordinate for binned builders.

namespace atracer {

/// Bin of coordinate c for nb bins of width 1/k starting at lo, clamped to
/// [0, nb - 1]; safe for huge k (no float-to-int overflow) and NaN (bin 0).
inline unsigned bin_index(float c, float lo, float k, unsigned nb) {
  const float f = (c - lo) * k;
  const auto last = static_cast<float>(nb - 1);
  return f >= last ? nb - 1 : (f > 0.0f ? static_cast<unsigned>(f) : 0u);
}

}  // namespace atracer
