#include "atracer/render/integrators.h"

#include "atracer/util/force_inline.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "atracer/render/local_light.h"
#include "atracer/util/error.h"
#include "atracer/util/parse.h"

namespace atracer {
namespace {

constexpr float kPi = std::numbers::pi_v<float>;

/// Orthonormal basis around unit n (Duff et al. 2017).
void basis(Vec3 n, Vec3& t, Vec3& b) {
  const float sign = std::copysign(1.0f, n.z);
  const float a = -1.0f / (sign + n.z);
  const float c = n.x * n.y * a;
  t = {1.0f + sign * n.x * n.x * a, sign * c, -sign * n.x};
  b = {c, sign + n.y * n.y * a, -n.y};
}

struct SurfaceHit {
  Vec3 p, n;  ///< Point and unit shading normal, on the side of ng.
  Vec3 ng;    ///< Unit geometric normal facing the incoming ray (ray origins are offset along it).
  bool entering = true;  ///< The ray arrived on the side the normal points to.
  const Material* material = nullptr;
  Vec3 albedo;
};

SurfaceHit surface(const RenderContext& ctx, const Ray& ray, const Hit& hit) {
  SurfaceHit s;
  s.ng = geometric_normal(ctx, hit.prim);
  s.entering = dot(s.ng, ray.dir) < 0;
  if (!s.entering) s.ng = -s.ng;
  s.n = shading_normal(ctx, hit, s.ng);
  s.p = ray.org + ray.dir * hit.t;
  s.material = &material_at(ctx, hit);
  s.albedo = albedo_at(ctx, hit);
  return s;
}

/// The raycast integrator's local term (local_light.h): ambient + Lambert with a shadow ray to the point light.
Vec3 local_shading(const RenderContext& ctx, const SurfaceHit& s, TraversalStats* stats) {
  float direct = 0.0f;
  Ray shadow;
  if (light_term(ctx.scene.light, s.p, s.n, s.ng, ctx.epsilon, direct, shadow) && ctx.occluded(shadow, stats)) direct = 0.0f;
  return local_colour(ctx.scene.light, s.albedo, direct);
}

bool visible(const RenderContext& ctx, Vec3 from, Vec3 n, Vec3 to, TraversalStats* stats) {
  Ray r{from + n * ctx.epsilon, 0.0f, {}, 1.0f - 1e-4f};
  r.dir = to - r.org;
  return !ctx.occluded(r, stats);
}

}  // namespace

Vec3 reflect(Vec3 d, Vec3 n) { return d - n * (2.0f * dot(d, n)); }

bool refract(Vec3 d, Vec3 n, float eta, Vec3& out) {
  const float cos_i = -dot(d, n);
  const float sin2_t = eta * eta * (1.0f - cos_i * cos_i);
  if (sin2_t > 1.0f) return false;
  const float cos_t = std::sqrt(1.0f - sin2_t);
  out = d * eta + n * (eta * cos_i - cos_t);
  return true;
}

float fresnel_dielectric(float cos_i, float eta_i, float eta_t) {
  const float sin_t = eta_i / eta_t * std::sqrt(std::max(0.0f, 1.0f - cos_i * cos_i));
  if (sin_t >= 1.0f) return 1.0f;
  const float cos_t = std::sqrt(std::max(0.0f, 1.0f - sin_t * sin_t));
  const float rs = (eta_i * cos_i - eta_t * cos_t) / (eta_i * cos_i + eta_t * cos_t);
  const float rp = (eta_t * cos_i - eta_i * cos_t) / (eta_t * cos_i + eta_i * cos_t);
  return 0.5f * (rs * rs + rp * rp);
}

namespace {

ATRACER_INLINE Vec3 cosine_direction(Vec3 n, Vec3 t, Vec3 b, Rng& rng) {
  // Malley's method: a uniform point (x, y) of the unit disk, lifted onto the
  // hemisphere, is cosine-distributed. The point by rejection from the square
  // [-1, 1)^2 (4 / pi tries on average): the polar form sqrt(u1) (cos, sin)(2 pi u2)
  // spent a sincosf call per direction, 3.6% of an AO frame of the kitchen.
  float x, y, r2;
  do {
    x = 2.0f * rng.uniform() - 1.0f;
    y = 2.0f * rng.uniform() - 1.0f;
    r2 = x * x + y * y;
  } while (!(r2 < 1.0f));
  return t * x + b * y + n * std::sqrt(1.0f - r2);
}

}  // namespace

Vec3 sample_cosine_hemisphere(Vec3 n, Vec3 t, Vec3 b, Rng& rng) { return cosine_direction(n, t, b, rng); }

Vec3 sample_cosine_hemisphere(Vec3 n, Rng& rng) {
  Vec3 t, b;
  basis(n, t, b);
  return sample_cosine_hemisphere(n, t, b, rng);
}

float ambient_occlusion(const RenderContext& ctx, Vec3 p, Vec3 n, unsigned samples, float distance, Rng& rng,
                        TraversalStats* stats) {
  unsigned open = 0;
  Vec3 t, b;
  basis(n, t, b);  // once for every sample
  const Vec3 org = p + n * ctx.epsilon;
  // The directions are drawn a group at a time, before their rays are
  // traced, from a copy of the stream held in registers: drawn one before
  // each ray, the stream's state went through memory on every draw, and the
  // draws, each waiting on the last, sat between two traversals.
  constexpr unsigned kGroup = 8;
  Vec3 dirs[kGroup];
  for (unsigned i = 0; i < samples; i += kGroup) {
    const unsigned m = std::min(kGroup, samples - i);
    Rng local = rng;
    for (unsigned k = 0; k < m; ++k) dirs[k] = cosine_direction(n, t, b, local);
    rng = local;
    for (unsigned k = 0; k < m; ++k) open += ctx.occluded(Ray{org, 0.0f, dirs[k], distance}, stats) ? 0u : 1u;
  }
  return samples ? static_cast<float>(open) / static_cast<float>(samples) : 1.0f;
}

Vec3 WhittedIntegrator::radiance(const RenderContext& ctx, Ray ray, Rng&, TraversalStats* stats) const {
  return trace(ctx, ray, 0, stats);
}

Vec3 WhittedIntegrator::trace(const RenderContext& ctx, Ray ray, unsigned depth, TraversalStats* stats) const {
  Hit hit;
  if (!ctx.intersect(ray, hit, stats)) return background(ray);
  const SurfaceHit s = surface(ctx, ray, hit);
  const Material& m = *s.material;
  const float ks = std::clamp(max_component(m.specular), 0.0f, 1.0f);
  const float tr = std::clamp(1.0f - m.opacity, 0.0f, 1.0f - ks);
  Vec3 c = local_shading(ctx, s, stats) * (1.0f - ks - tr);
  if (depth >= settings_.max_depth || (ks <= 0 && tr <= 0)) return c;
  const Vec3 d = normalize(ray.dir);
  const Vec3 refl = reflect(d, s.n);
  auto follow = [&](Vec3 dir, Vec3 offset_normal) {
    return trace(ctx, Ray{s.p + offset_normal * ctx.epsilon, 0.0f, dir, kInfinity}, depth + 1, stats);
  };
  if (ks > 0) c += m.specular * follow(refl, s.ng) * (ks / std::max(max_component(m.specular), 1e-6f));
  if (tr > 0) {
    // Entering: air -> material (eta = 1 / ior); leaving: material -> air.
    const float eta_i = s.entering ? 1.0f : m.ior, eta_t = s.entering ? m.ior : 1.0f;
    const float f = fresnel_dielectric(-dot(d, s.n), eta_i, eta_t);
    Vec3 t_dir;
    Vec3 transmitted;
    if (f < 1.0f && refract(d, s.n, eta_i / eta_t, t_dir)) transmitted = follow(normalize(t_dir), -s.ng);
    c += (follow(refl, s.ng) * f + transmitted * (1.0f - f)) * tr;
  }
  return c;
}

Vec3 AoIntegrator::radiance(const RenderContext& ctx, Ray ray, Rng& rng, TraversalStats* stats) const {
  Hit hit;
  if (!ctx.intersect(ray, hit, stats)) return background(ray);
  const SurfaceHit s = surface(ctx, ray, hit);
  const float distance = settings_.ao_distance > 0 ? settings_.ao_distance : 0.25f * ctx.diagonal;
  return s.albedo * ambient_occlusion(ctx, s.p, s.n, settings_.ao_samples, distance, rng, stats);
}

void AoIntegrator::radiance_batch(const RenderContext& ctx, std::span<const Ray> rays, std::span<Rng> rngs,
                                  std::span<Vec3> out, TraversalStats* stats) const {
  const CameraBatch camera = trace_camera_batch(ctx, rays, stats);
  const float distance = settings_.ao_distance > 0 ? settings_.ao_distance : 0.25f * ctx.diagonal;
  for (std::size_t i = 0; i < camera.size; ++i) {
    if (!camera.hit[i]) {
      out[i] = background(rays[i]);
      continue;
    }
    const SurfaceHit s = surface(ctx, rays[i], camera.hits[i]);
    out[i] = s.albedo * ambient_occlusion(ctx, s.p, s.n, settings_.ao_samples, distance, rngs[i], stats);
  }
}

Vec3 PathIntegrator::radiance(const RenderContext& ctx, Ray ray, Rng& rng, TraversalStats* stats) const {
  Vec3 L, throughput{1, 1, 1};
  const Scene& scene = ctx.scene;
  for (unsigned bounce = 0;; ++bounce) {
    Hit hit;
    if (!ctx.intersect(ray, hit, stats)) {
      L += throughput * scene.sky;
      break;
    }
    const SurfaceHit s = surface(ctx, ray, hit);
    L += throughput * s.material->emission;
    if (bounce >= settings_.max_depth) break;
    // A diffuse reflectance above 1 would create energy (an AFF `f` with Kd 1e20
    // overflowed the throughput to inf and then NaN): clamped to [0, 1] here.
    const Vec3 albedo = min(max(s.albedo, Vec3{0, 0, 0}), Vec3{1, 1, 1});
    const Vec3 f = albedo * (1.0f / kPi);  // Lambert BRDF
    // Next-event estimation: the point light (radiant intensity, 1/d^2 when it has falloff) ...
    if (scene.has_light && scene.light.intensity > 0) {
      const Vec3 to_light = scene.light.position - s.p;
      const float d2 = dot(to_light, to_light), cos_l = dot(s.n, to_light) / std::sqrt(d2);
      if (cos_l > 0 && visible(ctx, s.p, s.ng, scene.light.position, stats))
        L += throughput * f * scene.light.color * (scene.light.intensity * kPi * cos_l * (scene.light.falloff ? 1.0f / d2 : 1.0f));
    }
    // ... and one uniform point on each area light (pdf 1 / area).
    for (const AreaLight& a : scene.area_lights) {
      const Vec3 q = a.corner + a.u * rng.uniform() + a.v * rng.uniform();
      const Vec3 ln = cross(a.u, a.v);
      const float area = length(ln);
      const Vec3 w = q - s.p;
      const float d2 = dot(w, w), d = std::sqrt(d2);
      const float cos_x = dot(s.n, w) / d, cos_y = std::fabs(dot(ln, w)) / (area * d);
      if (cos_x > 0 && area > 0 && visible(ctx, s.p, s.ng, q, stats)) L += throughput * f * a.radiance * (cos_x * cos_y * area / d2);
    }
    // Bounce: cosine sampling makes f cos / pdf = albedo.
    throughput = throughput * albedo;
    if (bounce >= 3) {
      const float keep = std::min(0.95f, max_component(throughput));
      if (!(rng.uniform() < keep)) break;
      throughput = throughput / keep;
    }
    ray = Ray{s.p + s.ng * ctx.epsilon, 0.0f, sample_cosine_hemisphere(s.n, rng), kInfinity};
  }
  return L;
}

std::unique_ptr<Integrator> make_integrator(const std::string& name, const IntegratorSettings& settings) {
  if (name == "raycast") return std::make_unique<RaycastIntegrator>();
  if (name == "whitted") return std::make_unique<WhittedIntegrator>(settings);
  if (name == "ao") return std::make_unique<AoIntegrator>(settings);
  if (name == "path") return std::make_unique<PathIntegrator>(settings);
  throw Error("unknown render mode " + quote_token(name) + " (known: raycast, whitted, ao, path)");
}

std::vector<std::string> integrator_names() { return {"raycast", "whitted", "ao", "path"}; }

}  // namespace atracer
