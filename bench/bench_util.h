#pragma once
// Pieces the stand-alone benchmark programs share: option lists, medians,
// and the ray sets they time (camera rays; shadow, AO and diffuse rays from
// their hits; the camera rays in the renderer's 4x4 blocks).
#include <algorithm>
#include <sstream>
#include <string>
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/render/integrators.h"
#include "atracer/render/renderer.h"
#include "atracer/util/rng.h"

namespace atracer::bench {

/// "a,b,c" -> {"a", "b", "c"} (empty items dropped).
inline std::vector<std::string> split(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  for (std::string w; std::getline(ss, w, ',');)
    if (!w.empty()) out.push_back(w);
  return out;
}

inline double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0 : (v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]));
}

/// One ray through each pixel centre of a res x res image from the scene's camera.
inline std::vector<Ray> primary_rays(const Scene& scene, unsigned res) {
  const PinholeCamera cam(scene.camera, res, res);
  std::vector<Ray> rays(static_cast<std::size_t>(res) * res);
  for (unsigned y = 0; y < res; ++y)
    for (unsigned x = 0; x < res; ++x)
      rays[static_cast<std::size_t>(y) * res + x] = cam.ray(static_cast<float>(x) + 0.5f, static_cast<float>(y) + 0.5f);
  return rays;
}

/// Calls fn(p, n, ctx) for every hit of `primary`, found with a BVH: p the hit
/// point offset along the facing geometric normal n, as the renderer does.
template <class Fn>
void for_each_hit(const Scene& scene, const SceneView& view, const std::vector<Ray>& primary, Fn&& fn) {
  auto bvh = make_accel("bvh");
  build_structure(*bvh, view, {});
  const RenderContext ctx(*bvh, scene, view, scene.camera);
  for (const Ray& r0 : primary) {
    Ray r = r0;
    Hit h;
    if (!bvh->intersect(r, h)) continue;
    Vec3 n = geometric_normal(view, h.prim);
    if (dot(n, r.dir) > 0) n = -n;
    fn(r.org + r.dir * h.t + n * ctx.epsilon, n, ctx);
  }
}

/// A shadow ray (tmax 1) to the point light from every hit of `primary`.
inline std::vector<Ray> shadow_rays(const Scene& scene, const SceneView& view, const std::vector<Ray>& primary) {
  std::vector<Ray> shadow;
  for_each_hit(scene, view, primary, [&](Vec3 o, Vec3, const RenderContext&) {
    shadow.push_back({o, 0.0f, scene.light.position - o, 1.0f});
  });
  return shadow;
}

/// Four ambient-occlusion rays from every hit of `primary` (cosine-weighted
/// about the facing geometric normal, a quarter of the scene's diagonal
/// long, fixed seed), and one diffuse bounce per hit (unbounded), as `atracer
/// bench` makes its AO and diffuse columns.
inline void bounce_rays(const Scene& scene, const SceneView& view, const std::vector<Ray>& primary, std::vector<Ray>& ao,
                        std::vector<Ray>& diffuse) {
  Rng rng(12345);
  for_each_hit(scene, view, primary, [&](Vec3 p, Vec3 n, const RenderContext& ctx) {
    const float ao_len = 0.25f * ctx.diagonal;
    for (int k = 0; k < 4; ++k) ao.push_back({p, 0.0f, sample_cosine_hemisphere(n, rng), ao_len});
    diffuse.push_back({p, 0.0f, sample_cosine_hemisphere(n, rng), kInfinity});
  });
}

/// The rays of a res x res image (row by row) in 4x4 pixel blocks, the order
/// the renderer's packets take.
inline std::vector<Ray> blocked_rays(const std::vector<Ray>& rows, unsigned res) {
  std::vector<Ray> out;
  out.reserve(rows.size());
  for (unsigned by = 0; by < res; by += 4)
    for (unsigned bx = 0; bx < res; bx += 4)
      for (unsigned y = by; y < std::min(by + 4, res); ++y)
        for (unsigned x = bx; x < std::min(bx + 4, res); ++x) out.push_back(rows[static_cast<std::size_t>(y) * res + x]);
  return out;
}

}  // namespace atracer::bench
