#pragma once
// What the two-level tests share (two_level_test.cpp, instanced_accel_test.cpp, the glTF tests):
// the rays, and the comparison of a scene's two levels with brute force on
// its soup.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/accel/two_level/instanced_accel.h"
#include "atracer/core/ray.h"
#include "atracer/scene/instanced_frame.h"
#include "atracer/scene/instancing.h"
#include "atracer/util/rng.h"

namespace atracer::test {

/// Every structure that can be a bottom level (all but Embree's).
inline std::vector<std::string> bottom_levels() {
  std::vector<std::string> out;
  for (const std::string& n : accel_names())
    if (n.rfind("embree", 0) != 0) out.push_back(n);
  return out;
}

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

/// Each soup triangle's instance, written out from the description's
/// definition (the reference for InstancedAccel::instance_of and
/// Instancing::owners, so not a call of either).
inline std::vector<std::uint32_t> instance_owners(const Instancing& inst) {
  std::vector<std::uint32_t> owner(inst.instanced_triangles(), kInvalidId);
  for (std::size_t i = 0; i < inst.instances.size(); ++i)
    for (std::size_t k = 0; k < inst.meshes[inst.instances[i].mesh].triangle_count(); ++k)
      owner[inst.soup_of(static_cast<std::uint32_t>(inst.first_triangle[i] + k))] = static_cast<std::uint32_t>(i);
  return owner;
}

/// Rays from above a box (a forest's, a scene's) towards points inside it (fixed seed).
inline std::vector<Ray> rays_into(const BBox& box, std::size_t n, std::uint64_t seed) {
  Rng rng(seed);
  const Vec3 e = box.extent();
  std::vector<Ray> rays;
  for (std::size_t i = 0; i < n; ++i) {
    const Vec3 o{box.lo.x + e.x * rng.uniform(-0.2f, 1.2f), box.hi.y + e.y * rng.uniform(0.2f, 3.0f), box.lo.z + e.z * rng.uniform(-0.2f, 1.2f)};
    const Vec3 to{box.lo.x + e.x * rng.uniform(), box.lo.y + e.y * rng.uniform(), box.lo.z + e.z * rng.uniform()};
    rays.push_back({o, 0.0f, to - o, kInfinity});
  }
  return rays;
}

/// How many of `compared` rays may hit another triangle than brute force on
/// the soup (the instances' transforms round otherwise, so a ray through an
/// edge may find its neighbour): one in 200, rounded up, so that a
/// sanitizer run's few rays (90 for the robots) may hold one such ray too.
inline std::size_t allowed_other(std::size_t compared) { return (compared + 199) / 200; }

/// What compare_with_soup counted: rays compared, rays that hit another
/// triangle (or hit where the other missed), rays that hit alike.
struct SoupCounts {
  std::size_t compared = 0, other = 0, hits = 0;
};

/// Traces `rays` through a scene's two levels (`accel`, ours or Embree's, updated to the frame
/// of `soup`) and through brute force on the frame's soup: where both hit
/// the same triangle, t within 1e-4 and the hit's instance owner(prim);
/// where both agree, the same any hit.
template <class Owner>
void compare_with_soup(const Accel& accel, const SceneView& soup, const std::vector<Ray>& rays, Owner&& owner, SoupCounts& c) {
  const auto& two = dynamic_cast<const TwoLevelAccel&>(accel);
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
    EXPECT_EQ(two.instance_of(ha.prim), owner(ha.prim));
  }
}

/// The same through the batch calls, 16 rays at a time: intersect_batch's
/// hits and occluded_batch's answers against brute force on the soup.
template <class Owner>
void compare_batch_with_soup(const Accel& accel, const SceneView& soup, const std::vector<Ray>& rays, Owner&& owner,
                             SoupCounts& c) {
  const auto& two = dynamic_cast<const TwoLevelAccel&>(accel);
  auto brute = make_accel("brute");
  build_structure(*brute, soup, BuildConfig{});
  for (std::size_t b = 0; b < rays.size(); b += 16) {
    const std::size_t n = std::min<std::size_t>(16, rays.size() - b);
    const auto first = rays.begin() + static_cast<std::ptrdiff_t>(b);
    std::vector<Ray> traced(first, first + static_cast<std::ptrdiff_t>(n));
    const std::vector<Ray> shadow(traced);
    std::vector<Hit> hits(n);
    std::vector<std::uint8_t> occluded(n, 7);
    accel.intersect_batch(traced, hits);
    accel.occluded_batch(shadow, occluded);
    for (std::size_t i = 0; i < n; ++i) {
      Ray r = rays[b + i];
      Hit want;
      const bool hit = brute->intersect(r, want);
      ++c.compared;
      if (hits[i].valid() != hit || (hit && hits[i].prim != want.prim)) {
        ++c.other;
        continue;
      }
      EXPECT_EQ(occluded[i], hit ? 1 : 0);
      if (!hit) continue;
      ++c.hits;
      EXPECT_NEAR(hits[i].t, want.t, 1e-4f * want.t);
      EXPECT_EQ(traced[i].tmax, hits[i].t);
      EXPECT_EQ(two.instance_of(hits[i].prim), owner(hits[i].prim));
    }
  }
}

/// Each of `structures` as two levels over `scene`, built at each of
/// `frames` and traced as brute force on `flat` (the scene flattened):
/// test_rays(rays, seed + frame) a frame, origins times `origin_scale`; at
/// least one ray in `hit_share` hits, and hardly any hits another triangle.
inline void expect_frames_like_flat_soup(const Scene& scene, const Scene& flat, const std::vector<const char*>& structures,
                                         const std::vector<std::size_t>& frames, std::size_t rays, std::uint64_t seed, float origin_scale,
                                         std::size_t hit_share) {
  const std::vector<std::uint32_t> owner = instance_owners(*scene.instancing);
  for (const char* structure : structures) {
    SCOPED_TRACE(structure);
    auto accel = make_scene_accel(scene, structure);
    auto* two = dynamic_cast<TwoLevelAccel*>(accel.get());
    ASSERT_NE(two, nullptr);
    SoupCounts counts;
    for (const std::size_t f : frames) {
      const FrameData frame(scene, f), soup(flat, f);
      build_structure(*accel, frame.view(), BuildConfig{});
      std::vector<Ray> r = test_rays(rays, seed + f);
      for (Ray& ray : r) ray.org = ray.org * origin_scale;
      compare_with_soup(*accel, soup.view(), r, [&](std::uint32_t p) { return owner[p]; }, counts);
    }
    EXPECT_GT(counts.hits, counts.compared / hit_share);
    EXPECT_LE(counts.other, allowed_other(counts.compared)) << counts.other << " of " << counts.compared;
  }
}

}  // namespace atracer::test
