#pragma once
// Shared by the motion-blur render tests: a frame's linear radiance, and the
// check that a blurred frame is the mean of instant frames within their noise.
#include <algorithm>
#include <cstdint>
#include <cmath>
#include <string>
#include <vector>

#include "atracer/render/integrators.h"
#include "atracer/render/renderer.h"

namespace atracer::test {

inline std::vector<Vec3> render_linear(const RenderContext& ctx, const std::string& mode, unsigned size, unsigned spp, unsigned threads,
                                       std::uint64_t seed = 7) {
  RenderSettings rs;
  rs.width = rs.height = size;
  rs.spp = spp;
  rs.threads = threads;
  rs.seed = seed;
  return render(ctx, *make_integrator(mode), rs, false).linear;
}

/// The share of 4x4 blocks of `img` (size x size) within the noise of `spp`
/// instant frames whose per-pixel sums are `sum` and `sum_sq`: the blurred
/// frame jitters inside each pixel, the instants shoot through its centre,
/// so each block's mean must lie within 5 standard errors of the instants'
/// mean over the block, plus 0.01 for the jitter.
inline double blocks_within_noise(const std::vector<Vec3>& img, const std::vector<Vec3>& sum, const std::vector<Vec3>& sum_sq, unsigned size,
                                  unsigned spp) {
  unsigned ok = 0, total = 0;
  for (unsigned by = 0; by < size; by += 4)
    for (unsigned bx = 0; bx < size; bx += 4) {
      Vec3 a, b, var;
      for (unsigned y = by; y < by + 4; ++y)
        for (unsigned x = bx; x < bx + 4; ++x) {
          const std::size_t p = y * size + x;
          const Vec3 mean = sum[p] / static_cast<float>(spp);
          a += img[p] / 16.0f;
          b += mean / 16.0f;
          var += (sum_sq[p] / static_cast<float>(spp) - mean * mean) / 256.0f;
        }
      const float se = std::sqrt(std::max(0.0f, var.x + var.y + var.z) / static_cast<float>(spp));
      ++total;
      ok += length(a - b) <= 5.0f * se + 0.01f;
    }
  return static_cast<double>(ok) / total;
}

}  // namespace atracer::test
