// The grid points of the UV spheres (tessellate.h), for procedural.cpp and
// aff_tessellation.cpp alike.
#include "atracer/scene/tessellate.h"

#include <cmath>
#include <numbers>

namespace atracer {

Vec3 uv_sphere_point(unsigned ring, unsigned rings, unsigned seg, unsigned segs) {
  constexpr float kPi = std::numbers::pi_v<float>;
  const float theta = kPi * static_cast<float>(ring) / static_cast<float>(rings);
  const float phi = 2 * kPi * static_cast<float>(seg) / static_cast<float>(segs);
  return {std::sin(theta) * std::cos(phi), std::cos(theta), std::sin(theta) * std::sin(phi)};
}

}  // namespace atracer
