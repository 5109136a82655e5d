// Two-level scenes (accel/two_level): every structure as the bottom level,
// under mirrored, sheared, scaled and rotated instances, against two
// references:
//   - the brute-force loop over the instances, each tracing the ray taken
//     into its object space as the two-level trace takes it: the same
//     triangles and rays, so the answers agree as the conformance tests ask
//     (hit or miss exactly, t within 1e-5, a different triangle only where
//     it is hit at that t);
//   - brute force on the flattened scene (every instance's triangles moved
//     to the world), which sees other roundings: all but a few rays in a
//     thousand (those through a triangle's edge) agree on the triangle, and t
//     within 1e-4 (and 1e-5 in distance, for hits near the origin).
// Closest and any hit, single rays and batches, watertight, and a refit of
// one mesh. Fixed seeds. (Scenes traced through InstancedAccel:
// instanced_accel_test.cpp.)
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <sstream>

#include "atracer/accel/accel.h"
#include "atracer/accel/two_level/two_level.h"
#include "atracer/core/triangle.h"
#include "atracer/scene/procedural.h"
#include "atracer/util/rng.h"
#include "test_util.h"
#include "two_level_util.h"

namespace atracer::test {
namespace {

/// Meshes of the test: random triangles, a UV sphere, a closed torus.
struct Meshes {
  std::vector<Scene> scenes;
  std::vector<FrameData> frames;
  std::vector<SceneView> views() const {
    std::vector<SceneView> v;
    for (const FrameData& f : frames) v.push_back(f.view());
    return v;
  }
};

Meshes test_meshes() {
  Meshes m;
  m.scenes.push_back(make_random_triangles(sanitized_scale(600, 3), 7));
  m.scenes.push_back(make_sphere({0.5f, 0.5f, 0.5f}, 0.5f, 10, Material{}));
  m.scenes.push_back(make_closed_mesh("torus", 8));
  for (const Scene& s : m.scenes) m.frames.emplace_back(s, 0);
  return m;
}

/// Instances of every kind of transform: rotated, non-uniformly scaled,
/// sheared, mirrored (every third), spread over [-4, 4]^3; then two
/// identities.
std::vector<InstanceView> test_instances(std::size_t meshes, std::size_t n, std::uint64_t seed) {
  Rng rng(seed);
  auto uni = [&](float a, float b) { return a + (b - a) * rng.uniform(); };
  std::vector<InstanceView> out;
  for (std::size_t i = 0; i < n; ++i) {
    Affine shear;
    shear.m[0][1] = uni(-0.6f, 0.6f);
    shear.m[2][0] = uni(-0.4f, 0.4f);
    Affine s = Affine::scale({uni(0.3f, 2.0f), uni(0.3f, 2.0f), uni(0.3f, 2.0f)});
    if (i % 3 == 0) s = Affine::scale({-1, 1, 1}) * s;
    const Affine r = Affine::rotate({uni(-1, 1), uni(-1, 1), uni(-1, 1)}, uni(0, 2 * std::numbers::pi_v<float>));
    const Affine t = Affine::translate({uni(-4, 4), uni(-4, 4), uni(-4, 4)});
    out.push_back({static_cast<std::uint32_t>(i % meshes), t * r * shear * s});
  }
  // Two exact identities (a still part; the top level leaves them out and
  // traces them first, with the world rays).
  out.push_back({0, Affine{}});
  out.push_back({static_cast<std::uint32_t>(2 % meshes), Affine{}});
  return out;
}

/// The first reference: brute force per mesh, the instances in turn.
struct LoopReference {
  std::vector<std::unique_ptr<Accel>> meshes;
  std::vector<InstanceView> instances;
  std::vector<Affine> to_object;
  LoopReference(const std::vector<SceneView>& views, const std::vector<InstanceView>& inst, const BuildConfig& config)
      : instances(inst) {
    for (const SceneView& v : views) {
      meshes.push_back(make_accel("brute"));
      build_structure(*meshes.back(), v, config);
    }
    for (const InstanceView& i : inst) {
      Affine a;
      EXPECT_TRUE(i.to_world.inverse(a));
      to_object.push_back(a);
    }
  }
  Ray local(const Ray& r, std::size_t i) const {
    return {to_object[i].point(r.org), r.tmin, to_object[i].vector(r.dir), r.tmax};
  }
  InstanceHit intersect(Ray r) const {
    InstanceHit best;
    for (std::size_t i = 0; i < instances.size(); ++i) {
      Ray l = local(r, i);
      Hit h;
      if (meshes[instances[i].mesh]->intersect(l, h)) {
        r.tmax = h.t;
        best = {h, static_cast<std::uint32_t>(i)};
      }
    }
    return best;
  }
  bool occluded(const Ray& r) const {
    for (std::size_t i = 0; i < instances.size(); ++i)
      if (meshes[instances[i].mesh]->occluded(local(r, i))) return true;
    return false;
  }
};

/// Compares a two-level scene with the loop reference on every ray (closest
/// hit, and any hit on the whole ray and on half of the reference's t);
/// returns "" or what disagreed first, with the counts.
std::string compare_with_loop(const TwoLevel& two, const LoopReference& ref, const std::vector<SceneView>& views,
                              const std::vector<Ray>& rays, bool watertight) {
  std::size_t bad = 0, hits = 0;
  std::ostringstream first;
  for (std::size_t k = 0; k < rays.size(); ++k) {
    const InstanceHit want = ref.intersect(rays[k]);
    Ray r = rays[k];
    InstanceHit got;
    const bool hit = two.intersect(r, got);
    bool ok = hit == want.valid() && got.valid() == want.valid();
    if (ok && hit) {
      ++hits;
      const float tol = 1e-5f * std::fabs(want.hit.t);
      ok = std::fabs(got.hit.t - want.hit.t) <= tol && r.tmax == got.hit.t;
      if (ok && (got.instance != want.instance || got.hit.prim != want.hit.prim)) {
        // A tie: the reported triangle is hit at that t too.
        ok = got.instance < ref.instances.size() && got.hit.prim < views[ref.instances[got.instance].mesh].triangle_count();
        if (ok) {
          const Triangle t = views[ref.instances[got.instance].mesh].triangle(got.hit.prim);
          const Ray l = ref.local(rays[k], got.instance);
          float tt = 0, u = 0, v = 0;
          ok = (watertight ? intersect_triangle_watertight(ShearedRay(l), l.tmin, kInfinity, t.p0, t.p1, t.p2, tt, u, v)
                           : intersect_triangle(l.org, l.dir, l.tmin, kInfinity, t.p0, t.p1, t.p2, tt, u, v)) &&
               std::fabs(tt - want.hit.t) <= tol;
        }
      }
    }
    Ray half = rays[k];
    if (want.valid()) half.tmax = want.hit.t * 0.5f;
    ok = ok && two.occluded(rays[k]) == want.valid() && two.occluded(half) == ref.occluded(half);
    if (!ok && bad++ == 0)
      first << "ray " << k << ": loop " << (want.valid() ? std::to_string(want.instance) + "/" + std::to_string(want.hit.prim) : "miss")
            << ", two-level " << (hit ? std::to_string(got.instance) + "/" + std::to_string(got.hit.prim) : "miss") << "; ";
  }
  // The batch forms, in spans of 37 rays (more than one batch of 16 each).
  for (std::size_t b = 0; b < rays.size(); b += 37) {
    const std::size_t n = std::min<std::size_t>(37, rays.size() - b);
    std::vector<Ray> span(rays.begin() + static_cast<std::ptrdiff_t>(b), rays.begin() + static_cast<std::ptrdiff_t>(b + n));
    std::vector<InstanceHit> got(n);
    two.intersect_batch(span, got);
    std::vector<std::uint8_t> occ(n, 7);
    two.occluded_batch(std::vector<Ray>(rays.begin() + static_cast<std::ptrdiff_t>(b), rays.begin() + static_cast<std::ptrdiff_t>(b + n)), occ);
    for (std::size_t i = 0; i < n; ++i) {
      const InstanceHit want = ref.intersect(rays[b + i]);
      bool ok = got[i].valid() == want.valid() && (occ[i] != 0) == want.valid() && occ[i] <= 1;
      if (ok && want.valid()) {
        const float tol = 1e-5f * std::fabs(want.hit.t);
        ok = std::fabs(got[i].hit.t - want.hit.t) <= tol && span[i].tmax == got[i].hit.t;
        if (ok && (got[i].instance != want.instance || got[i].hit.prim != want.hit.prim)) {
          const Triangle t = views[ref.instances[got[i].instance].mesh].triangle(got[i].hit.prim);
          const Ray l = ref.local(rays[b + i], got[i].instance);
          float tt = 0, u = 0, v = 0;
          ok = (watertight ? intersect_triangle_watertight(ShearedRay(l), l.tmin, kInfinity, t.p0, t.p1, t.p2, tt, u, v)
                           : intersect_triangle(l.org, l.dir, l.tmin, kInfinity, t.p0, t.p1, t.p2, tt, u, v)) &&
               std::fabs(tt - want.hit.t) <= tol;
        }
      }
      if (!ok && bad++ == 0) first << "batch ray " << b + i << " disagrees; ";
    }
  }
  if (hits < rays.size() / 4) return "only " + std::to_string(hits) + " of " + std::to_string(rays.size()) + " rays hit: the test shows little";
  return bad ? first.str() + std::to_string(bad) + " of " + std::to_string(rays.size()) + " rays disagree" : "";
}

class BottomLevel : public ::testing::TestWithParam<std::string> {};

TEST_P(BottomLevel, EqualsTheInstanceLoopOnEveryRayClosestAndAnyHitAndWatertightAndAfterARefit) {
  Meshes m = test_meshes();
  const std::vector<InstanceView> inst = test_instances(m.scenes.size(), 24, 3);
  const std::vector<Ray> rays = test_rays(sanitized_scale(3000, 5), 11);
  for (const bool watertight : {false, true}) {
    BuildConfig config;
    config.watertight = watertight;
    config.threads = 2;
    TwoLevel two(GetParam());
    two.set_mesh_count(m.scenes.size());
    std::vector<SceneView> views = m.views();
    for (std::size_t k = 0; k < views.size(); ++k) two.build_mesh(k, views[k], config);
    two.build_top(inst, config);
    EXPECT_EQ(two.instance_count(), inst.size());
    EXPECT_EQ(two.direct_count(), 2u) << "the identities are traced beside the top level";
    const LoopReference ref(views, inst, config);
    EXPECT_EQ(compare_with_loop(two, ref, views, rays, watertight), "") << GetParam() << (watertight ? " watertight" : "");
    if (!two.mesh(0).supports_refit()) continue;
    // Mesh 0's vertices move; its structure is refitted, the top rebuilt.
    std::vector<Vec3> moved(views[0].positions.begin(), views[0].positions.end());
    Rng rng(5);
    for (Vec3& p : moved) p = p * 1.3f + Vec3{rng.uniform(), rng.uniform(), rng.uniform()} * 0.2f;
    views[0].positions = moved;
    two.refit_mesh(0, views[0]);
    two.build_top(inst, config);
    const LoopReference moved_ref(views, inst, config);
    EXPECT_EQ(compare_with_loop(two, moved_ref, views, rays, watertight), "") << GetParam() << " refit" << (watertight ? " watertight" : "");
  }
}

INSTANTIATE_TEST_SUITE_P(All, BottomLevel, ::testing::ValuesIn(bottom_levels()), structure_param_name);

// Against the flattened scene: the same triangles moved to the world.
TEST(TwoLevel, AgreesWithBruteForceOnTheFlattenedScene) {
  const Meshes m = test_meshes();
  const std::vector<SceneView> views = m.views();
  const std::vector<InstanceView> inst = test_instances(views.size(), 24, 3);
  const Scene flat = scene_from_triangles(flatten(views, inst), "flat");
  const FrameData ff(flat, 0);
  BuildConfig config;
  auto brute = make_accel("brute");
  build_structure(*brute, ff.view(), config);
  std::vector<std::uint32_t> offset{0};  // the flattened scene's first triangle of each instance
  for (const InstanceView& i : inst) offset.push_back(offset.back() + static_cast<std::uint32_t>(views[i.mesh].triangle_count()));
  TwoLevel two("bvh8");
  two.set_mesh_count(views.size());
  for (std::size_t k = 0; k < views.size(); ++k) two.build_mesh(k, views[k], config);
  two.build_top(inst, config);
  const std::vector<Ray> rays = test_rays(sanitized_scale(4000, 5), 13);
  std::size_t hits = 0, other = 0;
  for (const Ray& ray : rays) {
    Ray a = ray, b = ray;
    Hit h;
    InstanceHit g;
    const bool want = brute->intersect(a, h), got = two.intersect(b, g);
    if (want) ++hits;
    if (want != got || (want && offset[g.instance] + g.hit.prim != h.prim)) {
      ++other;
      continue;
    }
    // Relative to t, and to the coordinates' rounding for hits near the origin.
    if (want) {
      EXPECT_NEAR(g.hit.t, h.t, 1e-4f * h.t + 1e-5f / length(ray.dir));
    }
  }
  EXPECT_GT(hits, rays.size() / 4);
  EXPECT_LE(other, rays.size() / 500) << other << " of " << rays.size() << " rays hit another triangle than in the flattened scene";
}

// Watertight through instances: rays aimed at the vertices and edges of
// closed meshes (closed_mesh_probe_rays, the surface at t = 1), moved to the
// world by each instance's transform (an affine map keeps the parameter), all
// hit at t <= 1 under mirrored, sheared and scaled instances, for every
// bottom level.
TEST(TwoLevel, WatertightInstancesOfClosedMeshesLeakNoRay) {
  const std::vector<std::string> kinds{"icosphere", "torus"};
  Meshes m;
  m.scenes = {make_closed_mesh(kinds[0], 2), make_closed_mesh(kinds[1], 8)};
  for (const Scene& s : m.scenes) m.frames.emplace_back(s, 0);
  const std::vector<Scene>& scenes = m.scenes;
  const std::vector<SceneView> views = m.views();
  const std::vector<InstanceView> inst = test_instances(views.size(), 6, 21);
  std::vector<Ray> rays;
  for (std::size_t i = 0; i < inst.size(); ++i) {
    const std::uint32_t k = inst[i].mesh;
    for (Ray r : closed_mesh_probe_rays(kinds[k], scenes[k], kSanitized ? 1 : 2, 100 + i)) {
      r.org = inst[i].to_world.point(r.org);
      r.dir = inst[i].to_world.vector(r.dir);
      rays.push_back(r);
    }
  }
  BuildConfig config;
  config.watertight = true;
  for (const std::string& bottom : bottom_levels()) {
    TwoLevel two(bottom);
    two.set_mesh_count(views.size());
    for (std::size_t k = 0; k < views.size(); ++k) two.build_mesh(k, views[k], config);
    two.build_top(inst, config);
    std::size_t leaks = 0;
    for (const Ray& ray : rays) {
      Ray r = ray;
      InstanceHit h;
      if (!two.intersect(r, h) || h.hit.t > 1.0f + 1e-4f || !two.occluded(ray)) ++leaks;
    }
    EXPECT_EQ(leaks, 0u) << bottom << ": " << leaks << " of " << rays.size() << " probe rays passed through a closed instance";
  }
}

TEST(TwoLevel, RefusesWhatItCannotTrace) {
  const Meshes m = test_meshes();
  EXPECT_THROW(TwoLevel("embree"), Error);
  EXPECT_THROW(TwoLevel("no-such-structure"), Error);
  TwoLevel two("bvh");
  two.set_mesh_count(2);
  BuildConfig config;
  two.build_mesh(0, m.frames[0].view(), config);
  InstanceView ok{0, Affine{}};
  InstanceView unbuilt{1, Affine{}};
  InstanceView missing{7, Affine{}};
  InstanceView flat{0, Affine::scale({1, 0, 1})};
  InstanceView nan{0, Affine::translate({std::nanf(""), 0, 0})};
  for (const InstanceView& bad : {unbuilt, missing, flat, nan}) {
    const std::vector<InstanceView> list{ok, bad};
    EXPECT_THROW(two.build_top(list, config), Error);
  }
  EXPECT_THROW(two.refit_mesh(1, m.frames[1].view()), Error);
  // No instances: nothing is hit.
  two.build_top({}, config);
  Ray r{{0, 0, -5}, 0, {0, 0, 1}, kInfinity};
  InstanceHit h;
  EXPECT_FALSE(two.intersect(r, h));
  EXPECT_FALSE(two.occluded(r));
}

}  // namespace
}  // namespace atracer::test
