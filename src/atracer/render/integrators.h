#pragma once
/// \file Integrators beyond ray casting: Whitted ray tracing (mirror
/// reflection and refraction with Fresnel), ambient occlusion, and a path
/// tracer with next-event estimation; plus the optics they share, exposed for
/// tests. All randomness comes from the per-pixel stream render() passes in.
#include "atracer/render/renderer.h"

namespace atracer {

/// Mirror reflection of direction d about unit normal n.
Vec3 reflect(Vec3 d, Vec3 n);
/// Refraction of unit direction d through a surface with unit normal n facing
/// against d, eta = n_incident / n_transmitted (Snell). False on total
/// internal reflection.
bool refract(Vec3 d, Vec3 n, float eta, Vec3& out);
/// Unpolarised Fresnel reflectance of a dielectric for incidence cosine
/// cos_i > 0, from medium eta_i into eta_t (1 on total internal reflection).
float fresnel_dielectric(float cos_i, float eta_i, float eta_t);
/// Cosine-distributed direction about unit normal n (pdf cos / pi).
Vec3 sample_cosine_hemisphere(Vec3 n, Rng& rng);
/// The same about n with t, b completing an orthonormal basis (made once for many samples).
Vec3 sample_cosine_hemisphere(Vec3 n, Vec3 t, Vec3 b, Rng& rng);
/// Fraction of `samples` cosine-distributed rays from p about n that escape
/// within `distance` (1: open, 0: enclosed).
float ambient_occlusion(const RenderContext& ctx, Vec3 p, Vec3 n, unsigned samples, float distance, Rng& rng,
                        TraversalStats* stats);

/// Whitted 1980: local shading as in raycast, plus mirror reflection weighted
/// by the material's specular colour and refraction weighted by its
/// transparency (1 - opacity) with Fresnel at its index of refraction, to
/// settings.max_depth.
class WhittedIntegrator final : public Integrator {
 public:
  explicit WhittedIntegrator(const IntegratorSettings& s) : settings_(s) {}
  std::string name() const override { return "whitted"; }
  bool uses_random() const override { return false; }
  Vec3 radiance(const RenderContext& ctx, Ray ray, Rng& rng, TraversalStats* stats) const override;

 private:
  Vec3 trace(const RenderContext& ctx, Ray ray, unsigned depth, TraversalStats* stats) const;
  IntegratorSettings settings_;
};

/// Albedo times the ambient-occlusion visibility from settings.ao_samples rays.
/// Its batch form traces the camera rays as a packet (the AO rays, which
/// scatter over each hemisphere, go one by one).
class AoIntegrator final : public Integrator {
 public:
  explicit AoIntegrator(const IntegratorSettings& s) : settings_(s) {}
  std::string name() const override { return "ao"; }
  Vec3 radiance(const RenderContext& ctx, Ray ray, Rng& rng, TraversalStats* stats) const override;
  void radiance_batch(const RenderContext& ctx, std::span<const Ray> rays, std::span<Rng> rngs, std::span<Vec3> out,
                      TraversalStats* stats) const override;

 private:
  IntegratorSettings settings_;
};

/// Unidirectional path tracer for Lambertian surfaces: emission, next-event
/// estimation to the point light and to every area light, the sky for rays
/// that escape, cosine-sampled bounces and Russian roulette after 3 bounces,
/// up to settings.max_depth bounces. Linear radiance; render() tone-maps.
class PathIntegrator final : public Integrator {
 public:
  explicit PathIntegrator(const IntegratorSettings& s) : settings_(s) {}
  std::string name() const override { return "path"; }
  Vec3 radiance(const RenderContext& ctx, Ray ray, Rng& rng, TraversalStats* stats) const override;

 private:
  IntegratorSettings settings_;
};

}  // namespace atracer
