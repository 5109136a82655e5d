#pragma once
/// \file The raycast shading's local term, shared by the raycast integrator
/// (renderer.cpp, single rays and batches) and Whitted's local term
/// (integrators.cpp): an ambient of kAmbient plus Lambert from the point
/// light, 1/d^2 where it has falloff, behind a shadow ray. In two steps
/// around the shadow ray, so that a batch can trace the shadow rays of many
/// points at once.
#include <cmath>

#include "atracer/core/ray.h"
#include "atracer/core/vec.h"
#include "atracer/scene/scene.h"

namespace atracer {

/// The ambient fraction of the raycast shading.
inline constexpr float kAmbient = 0.15f;

/// The light's Lambert term at p (unit shading normal n, unit geometric
/// normal ng facing the ray), where the shadow ray is not blocked: cos x
/// falloff. Returns false (and leaves `direct` and `shadow_ray`) when the
/// light is behind the shading normal; else writes the shadow ray, from p
/// lifted off the surface along ng by `epsilon` to the light (t in [0, 1]).
[[gnu::always_inline]] inline bool light_term(const PointLight& light, Vec3 p, Vec3 n, Vec3 ng, float epsilon, float& direct,
                                              Ray& shadow_ray) {
  const Vec3 to_light = light.position - p;
  const float dist2 = dot(to_light, to_light);
  const float cos_l = dot(n, to_light) / std::sqrt(dist2);
  if (!(cos_l > 0)) return false;
  direct = cos_l * (light.falloff ? 1.0f / dist2 : 1.0f);
  shadow_ray.org = p + ng * epsilon;
  shadow_ray.dir = light.position - shadow_ray.org;
  shadow_ray.tmin = 0.0f;
  shadow_ray.tmax = 1.0f;
  return true;
}

/// The colour of a point of `albedo` lit by `direct` (0 in shadow).
inline Vec3 local_colour(const PointLight& light, Vec3 albedo, float direct) {
  return albedo * (light.color * (light.intensity * (1 - kAmbient) * direct) + Vec3{kAmbient, kAmbient, kAmbient});
}

}  // namespace atracer
