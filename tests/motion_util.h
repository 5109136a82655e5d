#pragma once
// Shared by the motion-blur render tests: a frame's linear radiance, and the
// check that a blurred frame is the mean of instant frames within their noise,
// and where a scene's instances are at a scene time.
#include <algorithm>
#include <cstdint>
#include <cmath>
#include <string>
#include <vector>

#include "atracer/core/affine_motion.h"
#include "atracer/render/integrators.h"
#include "atracer/render/renderer.h"
#include "atracer/scene/instancing.h"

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

/// The world at scene time `tau` in a scene of instances: each instance's
/// mesh under AffineMotion(frame f, frame f + 1, the mesh's box centre).at(tau
/// - f), f = floor(tau), as the soup numbers its triangles (every mesh here
/// is static).
inline std::vector<Vec3> instances_at(const Scene& scene, const SceneView& soup, double tau) {
  const Instancing& inst = *scene.instancing;
  const auto f = static_cast<std::size_t>(std::floor(tau));
  const auto fraction = static_cast<float>(tau - static_cast<double>(f));
  std::vector<Affine> a, b;
  inst.transforms(f, a);
  inst.transforms(std::min(f + 1, scene.frame_count() - 1), b);
  std::vector<Vec3> pos(soup.positions.begin(), soup.positions.end());
  for (std::size_t i = 0; i < inst.instances.size(); ++i) {
    const FrameData mesh(inst.meshes[inst.instances[i].mesh], 0);
    const SceneView mv = mesh.view();
    const Affine w = AffineMotion(a[i], b[i], mv.bounds().center()).at(fraction);
    for (std::size_t k = 0; k < mv.triangle_count(); ++k) {
      const std::size_t t = inst.soup_of(inst.first_triangle[i] + static_cast<std::uint32_t>(k));
      const Triangle tri = mv.triangle(k);
      pos[soup.indices[3 * t]] = w.point(tri.p0);
      pos[soup.indices[3 * t + 1]] = w.point(tri.p1);
      pos[soup.indices[3 * t + 2]] = w.point(tri.p2);
    }
  }
  return pos;
}

}  // namespace atracer::test
