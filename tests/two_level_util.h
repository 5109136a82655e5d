#pragma once
// What the two-level tests share (two_level_test.cpp, instanced_accel_test.cpp):
// the rays, and the comparison of a scene's two levels with brute force on
// its soup.
#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/accel/two_level/instanced_accel.h"
#include "atracer/core/ray.h"
#include "atracer/util/rng.h"

namespace atracer::test {

/// Rays from [-7, 7]^3 towards points of [-4, 4]^3 (not normalised), fixed seed.
inline std::vector<Ray> test_rays(std::size_t n, std::uint64_t seed) {
  Rng rng(seed);
  auto uni = [&](float a, float b) { return a + (b - a) * rng.uniform(); };
  std::vector<Ray> rays;
  for (std::size_t i = 0; i < n; ++i) {
    const Vec3 o{uni(-7, 7), uni(-7, 7), uni(-7, 7)};
    const Vec3 to{uni(-4, 4), uni(-4, 4), uni(-4, 4)};
    rays.push_back({o, 0.0f, to - o, kInfinity});
  }
  return rays;
}

/// What compare_with_soup counted: rays compared, rays that hit another
/// triangle (or hit where the other missed), rays that hit alike.
struct SoupCounts {
  std::size_t compared = 0, other = 0, hits = 0;
};

/// Traces `rays` through a scene's two levels (`accel`, updated to the frame
/// of `soup`) and through brute force on the frame's soup: where both hit
/// the same triangle, t within 1e-4 and the hit's instance owner(prim);
/// where both agree, the same any hit.
template <class Owner>
void compare_with_soup(const InstancedAccel& accel, const SceneView& soup, const std::vector<Ray>& rays, Owner&& owner, SoupCounts& c) {
  auto brute = make_accel("brute");
  build_structure(*brute, soup, BuildConfig{});
  for (const Ray& ray : rays) {
    Ray a = ray, b = ray;
    Hit ha, hb;
    const bool got = accel.intersect(a, ha), want = brute->intersect(b, hb);
    ++c.compared;
    if (got != want || (want && ha.prim != hb.prim)) {
      ++c.other;
      continue;
    }
    EXPECT_EQ(accel.occluded(ray), want);
    if (!want) continue;
    ++c.hits;
    EXPECT_NEAR(ha.t, hb.t, 1e-4f * hb.t);
    EXPECT_EQ(accel.instance_of(ha.prim), owner(ha.prim));
  }
}

}  // namespace atracer::test
