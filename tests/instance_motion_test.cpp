// Motion blur of instances (issue 47): AffineMotion's decomposition, its
// times and its swept boxes; TwoLevel with moving instances and meshes built
// for two ends against a loop over the instances at each ray's time; and a
// scene of spinning instances through the StructureUpdater with --shutter
// against brute force on the world's triangles where the instances are at
// that time (slerped, which the soup's lerp is not). Their blurred frames:
// instance_motion_render_test.cpp.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <sstream>

#include "atracer/accel/two_level/instanced_accel.h"
#include "atracer/accel/two_level/two_level.h"
#include "atracer/anim/updater.h"
#include "atracer/core/affine_motion.h"
#include "atracer/core/motion.h"
#include "atracer/core/triangle.h"
#include "atracer/scene/procedural.h"
#include "atracer/util/rng.h"
#include "motion_util.h"
#include "test_util.h"
#include "two_level_util.h"

namespace atracer::test {
namespace {

constexpr float kPi = std::numbers::pi_v<float>;

/// A random invertible transform: rotation, shear, non-uniform scale
/// (mirrored where `mirror`), translation in [-4, 4]^3.
Affine random_affine(Rng& rng, bool mirror) {
  auto uni = [&](float a, float b) { return a + (b - a) * rng.uniform(); };
  Affine shear;
  shear.m[0][1] = uni(-0.5f, 0.5f);
  shear.m[1][2] = uni(-0.3f, 0.3f);
  Affine s = Affine::scale({uni(0.4f, 2.0f), uni(0.4f, 2.0f), uni(0.4f, 2.0f)});
  if (mirror) s = Affine::scale({1, -1, 1}) * s;
  const Affine r = Affine::rotate({uni(-1, 1), uni(-1, 1), uni(-1, 1)}, uni(0, 2 * kPi));
  return Affine::translate({uni(-4, 4), uni(-4, 4), uni(-4, 4)}) * r * shear * s;
}

/// `a` moved on: turned by up to `turn` radians about a random axis through
/// its origin, scaled by up to 25%, shifted by up to 1.
Affine moved(const Affine& a, Rng& rng, float turn) {
  auto uni = [&](float lo, float hi) { return lo + (hi - lo) * rng.uniform(); };
  const Vec3 at{a.m[0][3], a.m[1][3], a.m[2][3]};
  const Affine spin = Affine::translate(at) * Affine::rotate({uni(-1, 1), uni(-1, 1), uni(-1, 1)}, uni(0, turn)) * Affine::translate(at * -1.0f);
  const float g = uni(0.8f, 1.25f);
  return Affine::translate({uni(-1, 1), uni(-1, 1), uni(-1, 1)}) * spin * a * Affine::scale({g, 1, 1});
}

float max_entry_difference(const Affine& a, const Affine& b) {
  float d = 0;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) d = std::max(d, std::fabs(a.m[r][c] - b.m[r][c]));
  return d;
}

bool contains(const BBox& outer, const BBox& inner) {
  for (int a = 0; a < 3; ++a)
    if (inner.lo[a] < outer.lo[a] || inner.hi[a] > outer.hi[a]) return false;
  return true;
}

TEST(AffineMotion, DecomposeAndComposeRoundTripWithMirrorsAndShear) {
  Rng rng(3);
  for (int k = 0; k < 200; ++k) {
    const Affine a = random_affine(rng, k % 3 == 0);
    const DecomposedAffine d = decompose(a);
    EXPECT_GT(d.scale[0], 0.0f);
    EXPECT_GT(d.scale[3], 0.0f);
    EXPECT_EQ(d.scale[5] < 0, a.determinant() < 0) << "a mirror is S's last diagonal entry";
    EXPECT_NEAR(dot(d.rotation, d.rotation), 1.0f, 1e-6f);
    EXPECT_LE(max_entry_difference(compose(d), a), 2e-5f) << k;
  }
  EXPECT_THROW(decompose(Affine::scale({1, 0, 1})), Error);
}

TEST(AffineMotion, EndsAreExactAndASpinTurnsOnItsArc) {
  Rng rng(5);
  const Affine open = random_affine(rng, false), close = moved(open, rng, 1.0f);
  const AffineMotion m(open, close);
  EXPECT_TRUE(m.moves());
  EXPECT_EQ(max_entry_difference(m.at(0.0f), open), 0.0f);
  EXPECT_EQ(max_entry_difference(m.at(1.0f), close), 0.0f);
  const AffineMotion still(open, open);
  EXPECT_FALSE(still.moves());
  EXPECT_EQ(max_entry_difference(still.at(0.37f), open), 0.0f);
  // A quarter turn about z, a doubling of scale and a shift of 2: halfway
  // it has turned by an eighth (the chord would shorten x to 0.71).
  const AffineMotion spin(Affine{}, Affine::translate({2, 0, 0}) * Affine::rotate({0, 0, 1}, kPi / 2) * Affine::scale({3, 3, 3}));
  const Affine half = spin.at(0.5f);
  const Vec3 x = half.vector({1, 0, 0});
  EXPECT_NEAR(x.x, 2 * std::cos(kPi / 4), 1e-5f);
  EXPECT_NEAR(x.y, 2 * std::sin(kPi / 4), 1e-5f);
  EXPECT_NEAR(x.z, 0.0f, 1e-6f);
  EXPECT_NEAR(half.m[0][3], 1.0f, 1e-6f);
  // About a pivot: a half turn about z of a part at (3, 0, 0) about itself
  // keeps its centre there all the way; about the origin it would pass it.
  const Affine part = Affine::translate({3, 0, 0});
  const Affine turned = Affine::translate({3, 0, 0}) * Affine::rotate({0, 0, 1}, kPi / 2);
  const AffineMotion about(part, turned, {0, 0, 0});
  const Vec3 c = about.at(0.5f).point({0, 0, 0});
  EXPECT_NEAR(c.x, 3.0f, 1e-5f);
  EXPECT_NEAR(c.y, 0.0f, 1e-5f);
  const Vec3 e = about.at(0.5f).point({1, 0, 0});
  EXPECT_NEAR(e.x, 3 + std::cos(kPi / 4), 1e-5f);
  EXPECT_NEAR(e.y, std::sin(kPi / 4), 1e-5f);
  const AffineMotion pivoted(Affine::translate({-3, 0, 0}), Affine::rotate({0, 0, 1}, kPi / 2) * Affine::translate({-3, 0, 0}), {3, 0, 0});
  EXPECT_NEAR(length(pivoted.at(0.5f).point({3, 0, 0})), 0.0f, 1e-5f) << "the pivot moves on its line";
  // A mirror stays a mirror all the way.
  const AffineMotion mirrored(Affine::scale({-1, 1, 1}), Affine::rotate({0, 1, 0}, 2.0f) * Affine::scale({-1, 2, 1}));
  for (float t = 0; t <= 1; t += 0.125f) EXPECT_LT(mirrored.at(t).determinant(), 0.0f) << t;
}

TEST(AffineMotion, TheSweptBoxHoldsTheInstanceAtEveryTimeAndIsTight) {
  Rng rng(9);
  const BBox object{{-0.5f, -1, 0}, {1.5f, 0.5f, 2}};
  for (int k = 0; k < 60; ++k) {
    const Affine open = random_affine(rng, k % 4 == 0);
    const AffineMotion m(open, moved(open, rng, k % 2 ? kPi : 0.3f), k % 3 ? object.center() : Vec3{5, -2, 1});
    const BBox swept = m.sweep(object);
    for (int s = 0; s <= 400; ++s) {
      const float t = static_cast<float>(s) / 400;
      ASSERT_TRUE(contains(swept, m.at(t).box(object))) << k << " at " << t;
    }
  }
  // A shift alone: the box of the two ends. A quarter turn of a square about
  // its centre: its corners reach sqrt(2) / 2, which the box may pass by 5% only
  // (its growth is a ball: z grows by as much).
  const BBox square{{-0.5f, -0.5f, -0.5f}, {0.5f, 0.5f, 0.5f}};
  const BBox slid = AffineMotion(Affine{}, Affine::translate({3, 0, 0})).sweep(square);
  EXPECT_NEAR(slid.lo.x, -0.5f, 1e-5f);
  EXPECT_NEAR(slid.hi.x, 3.5f, 1e-4f);
  EXPECT_NEAR(slid.hi.y, 0.5f, 1e-5f);
  const BBox turned = AffineMotion(Affine{}, Affine::rotate({0, 0, 1}, kPi / 2)).sweep(square);
  EXPECT_GE(turned.hi.x, std::sqrt(0.5f));
  EXPECT_LE(turned.hi.x, 1.05f * std::sqrt(0.5f));
  EXPECT_LE(turned.hi.z, 0.5f + 0.03f) << "grown by a ball of the turn (about 0.025 of the reach)";
}

/// Meshes for the two levels: random triangles that deform (their close
/// grown and shaken), a sphere and a torus that do not.
struct MovingMeshes {
  std::vector<Scene> scenes;
  std::vector<FrameData> frames;
  std::vector<Vec3> close0;  ///< Mesh 0 at the shutter's close.
  SceneView open(std::size_t m) const { return frames[m].view(); }
  SceneView close(std::size_t m) const {
    SceneView v = frames[m].view();
    if (m == 0) v.positions = close0;
    return v;
  }
};

MovingMeshes moving_meshes() {
  MovingMeshes m;
  m.scenes.push_back(make_random_triangles(sanitized_scale(400, 3), 7));
  m.scenes.push_back(make_sphere({0.5f, 0.5f, 0.5f}, 0.5f, 10, Material{}));
  m.scenes.push_back(make_closed_mesh("torus", 8));
  for (const Scene& s : m.scenes) m.frames.emplace_back(s, 0);
  Rng rng(4);
  for (const Vec3& p : m.frames[0].view().positions) m.close0.push_back(p * 1.2f + Vec3{rng.uniform(), rng.uniform(), rng.uniform()} * 0.15f);
  return m;
}

/// The loop reference at a time: every instance under AffineMotion::at, its
/// mesh's triangles lerped to the time, tested one after another.
struct TimedLoop {
  const MovingMeshes& meshes;
  std::vector<InstanceView> open, close;
  bool watertight;
  InstanceHit intersect(Ray ray, float time, bool any = false) const {
    InstanceHit best;
    for (std::size_t i = 0; i < open.size(); ++i) {
      Affine inv;
      const SceneView a = meshes.open(open[i].mesh), b = meshes.close(open[i].mesh);
      const Vec3 pivot = merge(a.bounds(), b.bounds()).center();  // the mesh's box over both ends
      if (!AffineMotion(open[i].to_world, close[i].to_world, pivot).at(time).inverse(inv)) continue;
      Ray l{inv.point(ray.org), ray.tmin, inv.vector(ray.dir), ray.tmax};
      for (std::size_t k = 0; k < a.triangle_count(); ++k) {
        const Triangle ta = a.triangle(k), tb = b.triangle(k);
        const Vec3 p0 = lerp_point(ta.p0, tb.p0, time), p1 = lerp_point(ta.p1, tb.p1, time), p2 = lerp_point(ta.p2, tb.p2, time);
        float t, u, v;
        const bool h = watertight ? intersect_triangle_watertight(ShearedRay(l), l.tmin, l.tmax, p0, p1, p2, t, u, v)
                                  : intersect_triangle(l.org, l.dir, l.tmin, l.tmax, p0, p1, p2, t, u, v);
        if (!h) continue;
        l.tmax = ray.tmax = t;
        best = {{t, static_cast<std::uint32_t>(k), u, v}, static_cast<std::uint32_t>(i)};
        if (any) return best;
      }
    }
    return best;
  }
};

class TwoLevelMotion : public ::testing::TestWithParam<std::string> {};

// Every ray at its own time, closest and any hit (the whole ray and half the
// reference's t), in both triangle-test modes: the hits of the loop (t
// within 1e-5; another triangle only where it is hit at that t too), and at
// time 0 the same as the untimed calls. The motion matters: most rays' hits
// at their times differ from time 0's.
TEST_P(TwoLevelMotion, EqualsTheLoopOverInstancesAtEveryRaysTime) {
  const MovingMeshes m = moving_meshes();
  Rng rng(11);
  TimedLoop ref{m, {}, {}, false};
  for (std::size_t i = 0; i < 18; ++i) {
    const auto mesh = static_cast<std::uint32_t>(i % 3);
    const Affine a = random_affine(rng, i % 5 == 0);
    ref.open.push_back({mesh, a});
    ref.close.push_back({mesh, i % 6 == 1 ? a : moved(a, rng, i % 2 ? 1.5f : 0.2f)});  // some still, some turning far
  }
  ref.open.push_back({1, Affine{}});  // an identity that stays (traced beside the top level)
  ref.close.push_back({1, Affine{}});
  ref.open.push_back({0, Affine{}});  // one that leaves the identity
  ref.close.push_back({0, Affine::translate({0.5f, 0, 0})});
  const std::vector<Ray> rays = test_rays(sanitized_scale(1500, 4), 21);
  std::vector<float> times;
  for (std::size_t k = 0; k < rays.size(); ++k) times.push_back(k % 40 == 0 ? 0.0f : k % 40 == 1 ? 1.0f : rng.uniform());
  for (const bool watertight : {false, true}) {
    SCOPED_TRACE(watertight ? "watertight" : "default");
    ref.watertight = watertight;
    BuildConfig config;
    config.watertight = watertight;
    TwoLevel two(GetParam());
    two.set_mesh_count(3);
    two.build_mesh_motion(0, m.open(0), m.close(0), config);
    two.build_mesh(1, m.open(1), config);
    two.build_mesh(2, m.open(2), config);
    two.build_top(ref.open, config, ref.close);
    EXPECT_TRUE(two.moves());
    EXPECT_EQ(two.direct_count(), 1u);
    TwoLevel still(GetParam());  // the open alone, built as without a shutter
    still.set_mesh_count(3);
    for (std::size_t k = 0; k < 3; ++k) still.build_mesh(k, m.open(k), config);
    still.build_top(ref.open, config);
    EXPECT_FALSE(still.moves());
    std::size_t bad = 0, hits = 0, moved_hits = 0;
    std::ostringstream first;
    for (std::size_t k = 0; k < rays.size(); ++k) {
      const float time = times[k];
      const InstanceHit want = ref.intersect(rays[k], time);
      Ray r = rays[k];
      InstanceHit got;
      const bool hit = two.intersect_at(r, time, got);
      bool ok = hit == want.valid();
      if (ok && hit) {
        ++hits;
        const float tol = 1e-5f * want.hit.t;
        ok = std::fabs(got.hit.t - want.hit.t) <= tol && r.tmax == got.hit.t;
        if (ok && (got.instance != want.instance || got.hit.prim != want.hit.prim)) {
          // A tie: the reported triangle is hit at that t too.
          TimedLoop one{m, {ref.open[got.instance]}, {ref.close[got.instance]}, watertight};
          const InstanceHit alone = one.intersect(rays[k], time);
          ok = alone.valid() && alone.hit.prim == got.hit.prim && std::fabs(alone.hit.t - want.hit.t) <= tol;
        }
      }
      Ray half = rays[k];
      if (want.valid()) half.tmax = want.hit.t * 0.5f;
      ok = ok && two.occluded_at(rays[k], time) == want.valid() && two.occluded_at(half, time) == ref.intersect(half, time, true).valid();
      // Time 0 is the static two levels of the shutter's open.
      Ray r0 = rays[k], r1 = rays[k];
      InstanceHit at0, plain;
      const bool h0 = two.intersect_at(r0, 0.0f, at0), hp = still.intersect(r1, plain);
      ok = ok && h0 == hp && (!h0 || at0.hit.t == plain.hit.t);
      if (hit != h0 || (hit && got.hit.t != at0.hit.t)) ++moved_hits;
      if (!ok && bad++ == 0)
        first << "ray " << k << " at " << time << ": loop " << (want.valid() ? std::to_string(want.instance) + "/" + std::to_string(want.hit.t) : "miss")
              << ", two levels " << (hit ? std::to_string(got.instance) + "/" + std::to_string(got.hit.t) : "miss") << "; ";
    }
    EXPECT_EQ(bad, 0u) << first.str() << bad << " of " << rays.size();
    EXPECT_GT(hits, rays.size() / 4);
    EXPECT_GT(moved_hits, hits / 3) << "the rays' times change what they hit";
    // Refitted to other ends: mesh 0 back at its open, instances as before.
    two.refit_mesh_motion(0, m.open(0), m.open(0));
    two.build_top(ref.open, config, ref.close);
    MovingMeshes back = moving_meshes();
    back.close0.assign(back.frames[0].view().positions.begin(), back.frames[0].view().positions.end());
    const TimedLoop ref_back{back, ref.open, ref.close, watertight};
    std::size_t bad_refit = 0;
    for (std::size_t k = 0; k < rays.size(); k += 3) {
      const InstanceHit want = ref_back.intersect(rays[k], times[k]);
      Ray r = rays[k];
      InstanceHit got;
      const bool hit = two.intersect_at(r, times[k], got);
      if (hit != want.valid() || (hit && std::fabs(got.hit.t - want.hit.t) > 1e-5f * want.hit.t)) ++bad_refit;
    }
    EXPECT_EQ(bad_refit, 0u) << "after the refit";
  }
}

std::vector<std::string> motion_bottoms() { return {"bvh8", "brute"}; }
INSTANTIATE_TEST_SUITE_P(All, TwoLevelMotion, ::testing::ValuesIn(motion_bottoms()), structure_param_name);

TEST(TwoLevelMotion, RefusesWhatItCannotBlur) {
  const MovingMeshes m = moving_meshes();
  TwoLevel sbvh("sbvh");
  sbvh.set_mesh_count(1);
  EXPECT_THROW(sbvh.build_mesh_motion(0, m.open(0), m.close(0), BuildConfig{}), Error);
  TwoLevel two("bvh8");
  two.set_mesh_count(2);
  two.build_mesh(0, m.open(0), BuildConfig{});
  EXPECT_THROW(two.refit_mesh_motion(0, m.open(0), m.close(0)), Error) << "not built for two ends";
  two.build_mesh(1, m.open(1), BuildConfig{});
  const std::vector<InstanceView> open{{0, Affine{}}, {1, Affine::translate({2, 0, 0})}};
  EXPECT_THROW(two.build_top(open, BuildConfig{}, std::vector<InstanceView>{{0, Affine{}}}), Error) << "a close for every instance";
  EXPECT_THROW(two.build_top(open, BuildConfig{}, std::vector<InstanceView>{{0, Affine{}}, {0, Affine{}}}), Error) << "the same meshes";
  EXPECT_THROW(two.build_top(open, BuildConfig{}, std::vector<InstanceView>{{0, Affine{}}, {1, Affine::scale({1, 0, 1})}}), Error)
      << "a close that cannot be inverted";
  two.build_top(open, BuildConfig{}, open);
  EXPECT_FALSE(two.moves()) << "the same transforms at both ends";
}

// A scene of spinning parts (make_rigid: each a mesh under a turning
// instance) through the updater with a shutter: its two levels blur the
// instances, and every ray at its time u hits what brute force hits on the
// world with every instance where it is at scene time f + O + S u (all but
// an edge's few), after a build and after a refit; with the whole frame
// interval open, with its first half (the close between two frames), and
// with its second (the open between two). The soup's lerp (what a blurred
// soup traces) is another scene: it differs on more rays.
class InstancedShutter : public ::testing::TestWithParam<Shutter> {};

TEST_P(InstancedShutter, TheUpdatersTwoLevelsTraceTheInstancesWhereTheyAreAtEachTime) {
  const Shutter shutter = GetParam();
  // The same scene under the sanitizers (fewer rays only): with a quarter
  // of its triangles the soup's lerp differed on too few rays to tell.
  const Scene scene = make_rigid(make_random_triangles(1200, 3), 12, 9);
  ASSERT_TRUE(scene.instancing);
  RebuildPolicy policy;
  policy.every = 2;
  StructureUpdater up(scene, "bvh8", BuildConfig{}, policy, {}, shutter);
  ASSERT_NE(dynamic_cast<const TwoLevelAccel*>(&up.accel()), nullptr);
  ASSERT_NE(up.motion(), nullptr);
  Rng rng(17);
  std::size_t lerp_other = 0, compared = 0;
  for (const std::size_t f : {4u, 5u}) {
    const UpdateStats u = up.update(f);
    EXPECT_EQ(u.rebuilt, f == 4) << f;
    const SceneView open = up.shutter_frames()->open(), close = up.shutter_frames()->close();
    auto lerped = make_motion_accel("brute");
    lerped->build_motion(open, close, BuildConfig{});
    const std::vector<Ray> rays = rays_into(open.bounds(), sanitized_scale(600, 2), 31 + f);
    SoupCounts c;
    for (const Ray& ray : rays) {
      const float time = rng.uniform();
      const double tau = static_cast<double>(f) + static_cast<double>(shutter.offset) + static_cast<double>(shutter.length * time);
      const std::vector<Vec3> at = instances_at(scene, open, tau);
      SceneView world = open;
      world.positions = at;
      auto brute = make_accel("brute");
      build_structure(*brute, world, BuildConfig{});
      Ray a = ray, b = ray, l = ray;
      Hit got, want, soup;
      const bool g = up.motion()->intersect_at(a, time, got), w = brute->intersect(b, want);
      ++c.compared;
      ++compared;
      if (lerped->intersect_at(l, time, soup) != w || (w && soup.prim != want.prim)) ++lerp_other;
      if (g != w || (w && got.prim != want.prim)) {
        ++c.other;
        continue;
      }
      EXPECT_EQ(up.motion()->occluded_at(ray, time), w);
      if (!w) continue;
      ++c.hits;
      EXPECT_NEAR(got.t, want.t, 1e-4f * want.t);
      // Shading sees the triangle where it was hit.
      Triangle tri;
      ASSERT_TRUE(up.motion()->triangle_at(got.prim, time, tri));
      const Triangle exact = world.triangle(got.prim);
      for (const auto& [p, q] : {std::pair{tri.p0, exact.p0}, std::pair{tri.p1, exact.p1}, std::pair{tri.p2, exact.p2}})
        EXPECT_LE(length(p - q), 1e-4f * (1 + length(q)));
    }
    EXPECT_GT(c.hits, c.compared / 5) << f;
    EXPECT_LE(c.other, allowed_other(c.compared)) << c.other << " of " << c.compared << " at frame " << f;
  }
  std::printf("rays whose hit the soup's lerp changes: %zu of %zu\n", lerp_other, compared);
  EXPECT_GT(lerp_other, 4 * allowed_other(compared)) << "the instances' arcs are not the soup's chords here";
}

INSTANTIATE_TEST_SUITE_P(All, InstancedShutter, ::testing::Values(Shutter{1.0f, 0.0f}, Shutter{0.5f, 0.0f}, Shutter{0.5f, 0.5f}),
                         [](const ::testing::TestParamInfo<Shutter>& p) {
                           return p.param.offset > 0 ? std::string("SecondHalf") : p.param.length < 1 ? std::string("FirstHalf") : std::string("Whole");
                         });

// A build whose soup is not where the instances are is refused, and leaves
// nothing to trace; the next good build traces again.
TEST(InstancedMotion, AFailedBuildLeavesNothingToTrace) {
  const Scene scene = make_rigid(make_random_triangles(200, 3), 6, 9);
  ShutterFrames ends(Shutter{1.0f, 0.0f});
  ends.load(scene, 2);
  auto made = make_scene_accel(scene, "bvh8");
  auto& accel = dynamic_cast<MotionAccel&>(*made);
  accel.build_motion(ends.open(), ends.close(), BuildConfig{});
  const std::vector<Ray> rays = rays_into(ends.open().bounds(), 200, 5);
  auto hits = [&] {
    std::size_t n = 0;
    for (Ray r : rays) {
      Hit h;
      n += accel.intersect_at(r, 0.5f, h);
    }
    return n;
  };
  const std::size_t before = hits();
  ASSERT_GT(before, 20u);
  std::vector<Vec3> shifted(ends.open().positions.begin(), ends.open().positions.end());
  for (Vec3& p : shifted) p = p + Vec3{1, 0, 0};
  SceneView wrong = ends.open();
  wrong.positions = shifted;
  EXPECT_THROW(accel.build_motion(wrong, ends.close(), BuildConfig{}), Error);
  EXPECT_EQ(hits(), 0u);
  Triangle t;
  EXPECT_FALSE(accel.triangle_at(0, 0.5f, t));
  EXPECT_THROW(accel.refit_motion(ends.open(), ends.close()), Error) << "no build to refit";
  accel.build_motion(ends.open(), ends.close(), BuildConfig{});
  EXPECT_EQ(hits(), before);
}

}  // namespace
}  // namespace atracer::test
