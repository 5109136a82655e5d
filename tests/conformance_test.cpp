// Every structure in the registry against brute force: procedural, degenerate
// and real scenes, every ray class, closest and any hit, before and after refit.
#include <algorithm>
#include <bit>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <utility>

#include "atracer/accel/serialize.h"
#include "atracer/scene/catalog.h"
#include "atracer/scene/procedural.h"
#include "conformance.h"
#include "test_util.h"

namespace atracer::test {
namespace {

/// Checks every registered structure against one brute-force reference per
/// frame (computed once, since it dominates the run time).
class Conformance : public ::testing::Test {
 protected:
  /// Builds each structure for `frame` and checks it; refits the structures in `refitted` to it and checks those too.
  void check_frame(const Scene& scene, std::size_t frame, const BuildConfig& config,
                   std::vector<std::unique_ptr<Accel>>* refitted = nullptr) {
    const FrameData data(scene, frame);
    const SceneView view = data.view();
    std::vector<Ray> rays = conformance_rays(view, scene.camera_at(frame), 1 + frame);
    if (kSanitized) {
      // Every other ray of every class under the sanitizers (brute force's
      // reference, rays x triangles, dominates there).
      std::vector<Ray> half;
      for (std::size_t i = 0; i < rays.size(); i += 2) half.push_back(rays[i]);
      rays = std::move(half);
    }
    const Reference ref = brute_reference(view, rays, config.watertight);
    for (const auto& name : structures_under_test()) {
      auto fresh = make_accel(name);
      fresh->build(view, config);
      EXPECT_EQ(compare_with_reference(*fresh, view, rays, ref), "")
          << scene.name << " frame " << frame << (config.watertight ? " (watertight build)" : " (build)");
    }
    if (refitted)
      for (auto& accel : *refitted) {
        accel->refit(view);
        EXPECT_EQ(compare_with_reference(*accel, view, rays, ref), "")
            << scene.name << " frame " << frame << " (refit from frame 0)";
      }
  }

  /// Static scene: one frame, default and extreme build settings.
  void check_static(const Scene& scene) {
    check_frame(scene, 0, BuildConfig{});
    BuildConfig tiny;
    tiny.bins = 2;
    tiny.max_leaf = 1;
    check_frame(scene, 0, tiny);
    BuildConfig watertight;
    watertight.watertight = true;
    check_frame(scene, 0, watertight);
  }

  /// Animation: a fresh build per checked frame, and each structure built at
  /// frame 0 then refitted through every frame (checked every `stride` frames and at the last).
  void check_animation(const Scene& scene, std::size_t stride = 1, bool watertight = false) {
    std::vector<std::unique_ptr<Accel>> refitted;
    const FrameData f0(scene, 0);
    BuildConfig config;
    config.watertight = watertight;
    for (const auto& name : structures_under_test()) {
      auto a = make_accel(name);
      if (!a->supports_refit()) continue;
      a->build(f0.view(), config);
      refitted.push_back(std::move(a));
    }
    // Under sanitizers every frame is still refitted, but a quarter as many are checked.
    const std::size_t step = kSanitized ? 4 * stride : stride;
    for (std::size_t f = 0; f < scene.frame_count(); ++f) {
      if (f % step != 0 && f + 1 != scene.frame_count()) {
        const FrameData data(scene, f);
        for (auto& a : refitted) a->refit(data.view());
        continue;
      }
      check_frame(scene, f, config, &refitted);
    }
  }
};

TEST_F(Conformance, RandomTriangles) { check_static(make_random_triangles(10000, 42)); }

TEST_F(Conformance, MarblesAnimationWithRefit) {
  MarblesParams p;
  p.marbles = 24;
  p.frames = 40;
  check_animation(make_marbles(p), 8);
}

TEST_F(Conformance, MarblesAnimationWithRefitWatertight) {
  // Marbles are closed spheres: rays through their shared edges, refitted frame to frame.
  MarblesParams p;
  p.marbles = 24;
  p.frames = 40;
  check_animation(make_marbles(p), 16, true);
}

TEST_F(Conformance, ExplodeAnimationWithRefit) {
  MarblesParams p;
  p.marbles = 16;
  p.frames = 1;
  Scene s = make_explode(make_marbles(p), 8, 3);
  s.name = "explode-marbles";
  check_animation(s);
}

TEST_F(Conformance, AllTrianglesInOnePlane) {
  Rng rng(5);
  std::vector<Triangle> t;
  for (int i = 0; i < 2000; ++i) {
    const Vec3 c{rng.uniform(-1, 1), rng.uniform(-1, 1), 0.0f};
    t.push_back({c, c + Vec3{rng.uniform(0, 0.1f), rng.uniform(-0.1f, 0.1f), 0}, c + Vec3{rng.uniform(-0.1f, 0.1f), 0.1f, 0}});
  }
  check_static(scene_from_triangles(t, "plane"));
}

TEST_F(Conformance, ManyIdenticalTriangles) {
  // Every ray through them tests them all: a quarter as many under sanitizers.
  std::vector<Triangle> t(sanitized_scale(3000, 4), Triangle{{0, 0, 0}, {1, 0, 0}, {0, 1, 0.5f}});
  t.push_back({{2, 2, 2}, {3, 2, 2}, {2, 3, 2}});
  check_static(scene_from_triangles(t, "identical"));
}

TEST_F(Conformance, OneTriangle) { check_static(scene_from_triangles({{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}}, "one")); }

TEST_F(Conformance, ZeroAreaTriangles) {
  Rng rng(9);
  std::vector<Triangle> t;
  for (int i = 0; i < 3000; ++i) {
    const Vec3 a{rng.uniform(), rng.uniform(), rng.uniform()};
    const Vec3 b = a + Vec3{rng.uniform(-0.05f, 0.05f), rng.uniform(-0.05f, 0.05f), rng.uniform(-0.05f, 0.05f)};
    const Vec3 c = b + Vec3{rng.uniform(-0.05f, 0.05f), rng.uniform(-0.05f, 0.05f), rng.uniform(-0.05f, 0.05f)};
    switch (i % 4) {
      case 0: t.push_back({a, a, a}); break;                  // a point
      case 1: t.push_back({a, b, a + (b - a) * 0.5f}); break;  // a line
      default: t.push_back({a, b, c}); break;
    }
  }
  check_static(scene_from_triangles(t, "zero-area"));
}

TEST_F(Conformance, SceneFarFromOrigin) {
  Scene s = make_random_triangles(5000, 11);
  std::vector<Vec3> p;
  s.frames->positions(0, p);
  for (Vec3& v : p) v = v * 100.0f + Vec3{1e6f, -1e6f, 1e6f};
  s.frames = std::make_shared<StoredFrames>(std::vector<std::vector<Vec3>>{p});
  s.name = "far";
  s.has_camera = s.has_light = false;
  ensure_camera_and_light(s);
  check_static(s);
}

/// Axis-aligned square walls far from the coordinates' origin, and rays that
/// start just in front of them with a small component towards them: where a
/// slab distance p * inv - o * inv cancels (bvh8's FMA slab test). Each wall
/// is a leaf under a box that is flat up to the few ulps by which
/// conservative_bounds() grows triangle boxes, so a slab test that errs
/// inward by more than that misses walls here (bvh8's margin applied with
/// the wrong sign, 4-8 ulps of the origin inward, fails this test). Rays along
/// the walls (a zero component) and grazing ones from far away too; every
/// structure against brute force, closest and any hit, single and batch.
TEST_F(Conformance, AxisAlignedWallsFarFromOriginAtGrazingAngles) {
  constexpr float kBase = 1.0e4f;  // ulp 2^-10 here
  // 6 x 6 squares, each in a plane of one axis, 40 apart: each square is a
  // leaf of its own, under a flat box.
  std::vector<Triangle> t;
  for (int k = 0; k < 27; ++k) {
    const int col = k % 3, row = (k / 3) % 3, layer = k / 9;
    const Vec3 c{kBase + 40.0f * static_cast<float>(col), kBase - 40.0f * static_cast<float>(row),
                 kBase + 40.0f * static_cast<float>(layer)};
    const int axis = k % 3, u = (axis + 1) % 3, v = (axis + 2) % 3;
    Vec3 e0, e1;
    e0[u] = 6.0f;
    e1[v] = 6.0f;
    t.push_back({c, c + e0, c + e0 + e1});
    t.push_back({c, c + e0 + e1, c + e1});
  }
  const Scene scene = scene_from_triangles(t, "far-walls");
  const FrameData f(scene, 0);
  Rng rng(17);
  std::vector<Ray> rays;
  for (int i = 0; i < 4000; ++i) {
    const Triangle& w = t[static_cast<std::size_t>(rng.below(static_cast<std::uint32_t>(t.size())))];
    const Vec3 on = w.p0 + (w.p1 - w.p0) * rng.uniform(0.05f, 0.45f) + (w.p2 - w.p0) * rng.uniform(0.05f, 0.45f);
    const Vec3 n = normalize(w.normal());
    // In front of the wall by 0.01-0.1 (10-100 ulps of the coordinates),
    // heading across it at a small angle, or (one ray in eight) along it.
    const float side = rng.uniform() < 0.5f ? 1.0f : -1.0f, gap = rng.uniform(0.01f, 0.1f);
    const Vec3 along = normalize(w.p1 - w.p0) * rng.uniform(-1, 1) + normalize(w.p2 - w.p0) * rng.uniform(-1, 1);
    const float towards = i % 8 == 0 ? 0.0f : rng.uniform(0.005f, 0.05f);
    const Vec3 org = on + n * (side * gap) - along * (gap / std::max(towards, 0.005f));
    const Vec3 dir = along + n * (-side * towards);
    if (i % 16 == 1) {  // grazing, from 1000 units away
      const Vec3 d = normalize(dir);
      rays.push_back(Ray{on - d * 1000.0f + n * (side * gap), 0.0f, d, kInfinity});
    } else {
      rays.push_back(Ray{org, 0.0f, dir, kInfinity});
    }
  }
  const Reference ref = brute_reference(f.view(), rays, false);
  std::size_t hits = 0;
  for (const Hit& h : ref.hits) hits += h.valid();
  EXPECT_GT(hits, rays.size() / 2) << "most rays should hit a wall: the test shows nothing otherwise";
  for (const auto& name : structures_under_test()) {
    auto a = make_accel(name);
    BuildConfig tiny;
    tiny.max_leaf = 1;
    tiny.bins = 2;
    for (const BuildConfig& config : {BuildConfig{}, tiny}) {
      a->build(f.view(), config);
      EXPECT_EQ(compare_with_reference(*a, f.view(), rays, ref), "") << name << " mlt " << config.max_leaf;
    }
  }
}

TEST_F(Conformance, WooddollEveryFrameWithRefit) {
  ATRACER_REQUIRE_SHARED_SCENES();
  const Scene s = Catalog::builtin().load("wooddoll", shared_scenes());
  ASSERT_EQ(s.frame_count(), 29u);
  check_animation(s);
}


TEST_F(Conformance, Hand) {
  ATRACER_REQUIRE_SHARED_SCENES();
  check_frame(Catalog::builtin().load("hand", shared_scenes()), 0, BuildConfig{});
}
TEST_F(Conformance, Toasters) {
  ATRACER_REQUIRE_SHARED_SCENES();
  check_frame(Catalog::builtin().load("toasters", shared_scenes()), 0, BuildConfig{});
}
TEST_F(Conformance, Bunny) {
  ATRACER_REQUIRE_SHARED_SCENES();
  check_frame(Catalog::builtin().load("bunny", shared_scenes()), 0, BuildConfig{});
}
TEST_F(Conformance, Sponza) {
  ATRACER_REQUIRE_SHARED_SCENES();
  check_frame(Catalog::builtin().load("sponza", shared_scenes()), 0, BuildConfig{});
}

/// Each of `names`, built with `config` on frame 0 of each scene, agrees with
/// brute force (one reference per scene and frame for all of them): as
/// built, with `loaded` also loaded back from its saved bytes, and refitted
/// to the scene's last frame.
void check_structures(std::initializer_list<const char*> names, const std::vector<const Scene*>& scenes, const BuildConfig& config,
                      bool loaded) {
  for (const Scene* scene : scenes) {
    FrameData f(*scene, 0);
    std::vector<Ray> rays = conformance_rays(f.view(), scene->camera_at(0), 3);
    const Reference ref = brute_reference(f.view(), rays, config.watertight);
    std::vector<std::unique_ptr<Accel>> built;
    for (const char* name : names) {
      built.push_back(make_accel(name));
      Accel& a = *built.back();
      a.build(f.view(), config);
      EXPECT_EQ(compare_with_reference(a, f.view(), rays, ref), "") << name << " on " << scene->name << ": build";
      EXPECT_EQ(a.leaf_layout(), config.leaf_layout) << name;
      if (loaded) {
        const auto back = load_structure(save_structure(a, f.view(), config), "saved.ats", f.view());
        EXPECT_EQ(back->leaf_layout(), config.leaf_layout) << name << " loaded";
        EXPECT_EQ(compare_with_reference(*back, f.view(), rays, ref), "") << name << " on " << scene->name << ": loaded";
      }
    }
    if (scene->frame_count() < 2) continue;
    f.load(*scene, scene->frame_count() - 1);
    rays = conformance_rays(f.view(), scene->camera_at(0), 4);
    const Reference last = brute_reference(f.view(), rays, config.watertight);
    for (auto& a : built) {
      if (!a->supports_refit()) continue;
      a->refit(f.view());
      EXPECT_EQ(compare_with_reference(*a, f.view(), rays, last), "") << a->name() << " on " << scene->name << ": refit";
    }
  }
}

/// Random triangles, an explosion, and (with `real`) toasters where the
/// shared scenes are (callers leave it out under the sanitizers).
struct SmallScenes {
  Scene random = make_random_triangles(sanitized_scale(3000, 3), 17);
  Scene explode = make_explode(make_closed_mesh("icosphere", kSanitized ? 3 : 4), 10, 5);
  std::optional<Scene> toasters = have_shared_scenes() ? std::optional<Scene>(Catalog::builtin().load("toasters", shared_scenes())) : std::nullopt;
  std::vector<const Scene*> all(bool real) const {
    std::vector<const Scene*> v = {&random, &explode};
    if (toasters && real) v.push_back(&*toasters);
    return v;
  }
};

// --split: sbih, sbih2 and the wide sbih2x8/x16 under every plane rule (and
// with SAH leaves) agree with brute force on random triangles, a real scene,
// and an explosion after refit (the default rule, wide, in every other test).
TEST_F(Conformance, EverySplitRuleBeforeAndAfterRefit) {
  const SmallScenes scenes;
  for (const auto& [rule, sah_leaves] : {std::pair{FourWaySplit::thesis, false}, std::pair{FourWaySplit::optimal, false},
                                         std::pair{FourWaySplit::interval, false}, std::pair{FourWaySplit::interval, true},
                                         std::pair{FourWaySplit::visit, false}, std::pair{FourWaySplit::visit, true},
                                         std::pair{FourWaySplit::wide, true}, std::pair{FourWaySplit::binary, false}}) {
    BuildConfig c;
    c.split = rule;
    c.sah_leaves = sah_leaves;
    SCOPED_TRACE(std::string(four_way_split_name(rule)) + (sah_leaves ? ", SAH leaves" : ""));
    // Under the sanitizers: no real scene, and sbih2x16 (sbih2x8's template) left to the release run.
    if (kSanitized) check_structures({"sbih", "sbih2", "sbih2x8"}, scenes.all(false), c, false);
    else check_structures({"sbih", "sbih2", "sbih2x8", "sbih2x16"}, scenes.all(true), c, false);
  }
}

// --leaf-layout index: every structure that honours it agrees with brute
// force under both triangle tests, built, loaded from its saved bytes (the
// layout travels in the header) and refitted; with no triangle copies.
TEST_F(Conformance, IndexLeafLayoutBuiltLoadedAndRefitted) {
  const SmallScenes scenes;
  for (const bool watertight : {false, true}) {
    BuildConfig c;
    c.leaf_layout = LeafLayout::index;
    c.watertight = watertight;
    SCOPED_TRACE(watertight ? "watertight" : "Moeller-Trumbore");
    // Under the sanitizers sbih2x16 (sbih2x8's template) is left to the
    // release run, as in EverySplitRuleBeforeAndAfterRefit: on an AVX2
    // machine its 16 lanes are two halves, and ASan's build took over 600 s.
    if (kSanitized) check_structures({"bih", "kdtree", "sbih", "sbih2", "sbih2x8"}, scenes.all(false), c, true);
    else check_structures({"bih", "kdtree", "sbih", "sbih2", "sbih2x8", "sbih2x16"}, scenes.all(true), c, true);
    FrameData f(scenes.random, 0);
    for (const char* name : {"bih", "kdtree", "sbih", "sbih2", "sbih2x8", "sbih2x16"}) {
      auto a = make_accel(name);
      a->build(f.view(), c);
      EXPECT_EQ(a->memory().triangle_bytes, 0u) << name;
    }
  }
}

/// No triangles at all: every structure (Embree and brute force too) builds,
/// refits and traces alike: every ray misses, and refit is no error (it threw
/// in sbvh, bih, sbih and sbih2 but not in bvh or brute).
TEST(ConformanceEmpty, ZeroTrianglesBuildRefitAndMissAlike) {
  const std::vector<Vec3> positions;
  const std::vector<std::uint32_t> indices;
  const SceneView empty{positions, indices};
  std::vector<Ray> rays;
  for (int i = 0; i < 64; ++i) {
    Ray r;
    r.org = {0.1f * static_cast<float>(i), -1, 0.5f};
    r.dir = {0.01f * static_cast<float>(i % 7), 1, -0.2f};
    rays.push_back(r);
  }
  for (const std::string& name : accel_names()) {
    auto a = make_accel(name);
    a->build(empty, BuildConfig{});
    EXPECT_NO_THROW(a->refit(empty)) << name;
    for (Ray r : rays) {
      Hit h;
      EXPECT_FALSE(a->intersect(r, h)) << name;
      EXPECT_FALSE(h.valid()) << name;
      EXPECT_FALSE(a->occluded(r)) << name;
    }
    std::vector<Ray> batch = rays;
    std::vector<Hit> hits(batch.size());
    std::vector<std::uint8_t> occ(batch.size(), 1);
    a->intersect_batch(batch, hits);
    a->occluded_batch(rays, occ);
    for (std::size_t i = 0; i < rays.size(); ++i) {
      EXPECT_FALSE(hits[i].valid()) << name;
      EXPECT_EQ(occ[i], 0) << name;
    }
  }
}

/// Refit reads each leaf slot's vertex indices once after a build (see
/// SlotCorners), so it must notice a view whose index array is another one,
/// and refuse one that lacks the build's triangles or vertices, without
/// touching the structure. For every refittable structure, in both leaf layouts.
TEST(ConformanceRefit, ReadsANewIndexArrayAndRefusesAnotherTopology) {
  const Scene scene = make_random_triangles(1500, 11);
  const FrameData f0(scene, 0);
  const SceneView view = f0.view();
  const std::size_t n = view.triangle_count();
  // Another index array (another address): triangle i takes triangle i+1's
  // corners, so a stale cache answers with the old triangles and fails.
  std::vector<std::uint32_t> moved(view.indices.size());
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t c = 0; c < 3; ++c) moved[3 * i + c] = view.indices[3 * ((i + 1) % n) + c];
  const SceneView other{view.positions, moved};
  std::vector<Ray> rays = conformance_rays(other, scene.camera, 5);
  if (kSanitized) {  // every eighth ray of each class there
    std::vector<Ray> some;
    for (std::size_t i = 0; i < rays.size(); i += 8) some.push_back(rays[i]);
    rays = std::move(some);
  }
  const Reference ref = brute_reference(other, rays);
  std::vector<Ray> few_rays;  // every eighth, for the checks after each refusal
  for (std::size_t i = 0; i < rays.size(); i += 8) few_rays.push_back(rays[i]);
  const Reference few_ref = brute_reference(other, few_rays);
  std::uint32_t used = 0;
  for (std::uint32_t v : view.indices) used = std::max(used, v);
  // A refused view must leave the structure as it was: each one is made of
  // its own copies, refused, destroyed, and then the structure traced (so a
  // structure that kept pointing at it reads freed memory, which ASan sees).
  // `copy_indices`: the view gets its own copy of the first `triangles` of
  // `moved` (another index array); else `moved` itself (the cached one).
  auto refuse = [&](Accel& a, std::size_t triangles, std::size_t vertices, bool copy_indices, const char* what) {
    {
      std::vector<Vec3> p(view.positions.begin(), view.positions.begin() + static_cast<std::ptrdiff_t>(vertices));
      const std::vector<std::uint32_t> i(moved.begin(), moved.begin() + static_cast<std::ptrdiff_t>(3 * triangles));
      EXPECT_THROW(a.refit(SceneView{p, copy_indices ? std::span<const std::uint32_t>(i) : std::span<const std::uint32_t>(moved)}),
                   Error)
          << what;
      std::fill(p.begin(), p.end(), Vec3{kInfinity, kInfinity, kInfinity});  // what a stale pointer would read, without ASan
    }
    EXPECT_EQ(compare_with_reference(a, other, few_rays, few_ref), "") << "traced after refusing " << what;
  };
  for (const LeafLayout layout : {LeafLayout::copy, LeafLayout::index}) {
    BuildConfig c;
    c.leaf_layout = layout;
    for (const auto& name : structures_under_test()) {
      auto a = make_accel(name);
      if (!a->supports_refit()) continue;
      SCOPED_TRACE(name + (layout == LeafLayout::index ? " (index layout)" : ""));
      a->build(view, c);
      a->refit(view);  // reads the slots' indices
      a->refit(other);
      EXPECT_EQ(compare_with_reference(*a, other, rays, ref), "") << "refit to another index array";
      refuse(*a, n - 10, view.positions.size(), true, "a view with fewer triangles");
      refuse(*a, n, used, true, "a view with too few vertices");
      refuse(*a, n, used, false, "the cached index array with too few vertices");
      a->refit(other);
      EXPECT_EQ(compare_with_reference(*a, other, rays, ref), "") << "refit after the refused ones";
    }
  }
}

TEST(ConformanceStructures, CoverEveryRegisteredStructure) {
  const auto s = structures_under_test();
  for (const char* name : {"bvh", "sbvh", "bvh8", "bih", "sbih", "sbih2", "kdtree"})
    EXPECT_NE(std::find(s.begin(), s.end(), name), s.end()) << name;
}

TEST(ConformanceRays, AtLeastTenThousandRaysInSixClasses) {
  const Scene s = make_random_triangles(100, 1);
  const FrameData f(s, 0);
  EXPECT_GE(conformance_rays(f.view(), s.camera, 1).size(), 10000u);
}

/// The harness must be able to fail: a structure that misses triangles is caught.
TEST(ConformanceHarness, DetectsAStructureThatDropsTriangles) {
  Scene s = make_random_triangles(2000, 3);
  const FrameData full(s, 0);
  const std::vector<Ray> rays = conformance_rays(full.view(), s.camera, 2);
  const Reference ref = brute_reference(full.view(), rays);
  // Build the BVH over all but the last 100 triangles: it must disagree with the reference.
  const SceneView partial{full.view().positions, full.view().indices.subspan(0, 3 * 1900)};
  auto bvh = make_accel("bvh");
  bvh->build(partial, BuildConfig{});
  EXPECT_NE(compare_with_reference(*bvh, full.view(), rays, ref), "");
}

// brute_reference() keeps its answers on disk for the other test processes:
// what it reads back is what brute force traces, a scene that differs in one
// vertex or a watertight reference gets its own answers, and a damaged file
// (the wrong size) is traced again, not read.
TEST(ConformanceHarness, TheCachedBruteForceReferenceIsTheTracedOne) {
  Scene s = make_random_triangles(500, 29);
  const FrameData f(s, 0);
  const std::vector<Ray> rays = conformance_rays(f.view(), s.camera, 5);
  auto same = [](const Reference& a, const Reference& b) {
    if (a.hits.size() != b.hits.size() || a.occluded_half != b.occluded_half) return false;
    auto bits = [](float x) { return std::bit_cast<std::uint32_t>(x); };
    for (std::size_t i = 0; i < a.hits.size(); ++i) {
      const Hit &x = a.hits[i], &y = b.hits[i];
      if (bits(x.t) != bits(y.t) || x.prim != y.prim || bits(x.u) != bits(y.u) || bits(x.v) != bits(y.v)) return false;
    }
    return true;
  };
  const Reference traced = trace_brute_reference(f.view(), rays, false);
  // Its own folder: the other tests' processes write into the shared one meanwhile.
  const auto dir = std::filesystem::path(temp_dir("brute_cache_test"));
  auto brute_reference = [&dir](const SceneView& v, const std::vector<Ray>& r, bool watertight = false) {
    return cached_brute_reference(dir, v, r, watertight);
  };
  auto files = [&] {
    std::size_t n = 0;
    for (const auto& e : std::filesystem::directory_iterator(dir)) n += e.path().extension() == ".ref";
    return n;
  };
  brute_reference(f.view(), rays);
  const std::size_t before = files();
  EXPECT_EQ(before, 1u) << "the first call writes one file";
  EXPECT_TRUE(same(brute_reference(f.view(), rays), traced)) << "read back from the cache";
  EXPECT_EQ(files(), before) << "the second call reads the first one's file";
  EXPECT_TRUE(same(brute_reference(f.view(), rays, true), trace_brute_reference(f.view(), rays, true)));
  EXPECT_EQ(files(), before + 1) << "the watertight reference has its own file";
  // One vertex moved: another scene, another file, its own answers.
  std::vector<Vec3> moved(f.view().positions.begin(), f.view().positions.end());
  moved[0] = moved[0] + Vec3{0.5f, 0.25f, 0.0f};
  const SceneView other{moved, f.view().indices};
  EXPECT_TRUE(same(brute_reference(other, rays), trace_brute_reference(other, rays, false)));
  EXPECT_EQ(files(), before + 2);
  // Every file truncated by a byte: each is traced again and rewritten whole.
  for (const auto& e : std::filesystem::directory_iterator(dir))
    if (e.path().extension() == ".ref") std::filesystem::resize_file(e.path(), e.file_size() - 1);
  EXPECT_TRUE(same(brute_reference(f.view(), rays), traced)) << "a damaged file is not read";
  EXPECT_TRUE(same(brute_reference(f.view(), rays), traced)) << "and is rewritten";
}

}  // namespace
}  // namespace atracer::test

#ifdef ATRACER_HAVE_EMBREE
namespace atracer::test {
namespace {

/// Embree uses its own watertight triangle test, so hits exactly at edges and
/// vertices differ from Moeller-Trumbore's (which can slip between two
/// triangles there). Every general ray must agree (same hit or miss, t within
/// 1e-4 relative, same any-hit answer); of the rays aimed exactly at vertices
/// and edges, at least 80% (measured: 88-92%). The same holds for its batch
/// calls (rtcIntersect16 and rtcOccluded16, Embree's packet kernels).
/// Rays before the vertex- and edge-aimed classes of conformance_rays().
constexpr std::size_t kGeneralRays = 2500 + 2500 + 1500 + 1500;

void expect_embree_agrees(Accel& embree, const SceneView& view, const std::vector<Ray>& rays, const Reference& ref) {
  std::vector<Ray> batch = rays;
  std::vector<Hit> batch_hits(rays.size());
  std::vector<std::uint8_t> batch_occ(rays.size(), 2);
  embree.intersect_batch(batch, batch_hits);
  embree.occluded_batch(rays, batch_occ);
  for (int path = 0; path < 2; ++path) {
    std::size_t agree = 0, agree_general = 0;
    for (std::size_t i = 0; i < rays.size(); ++i) {
      Ray r = rays[i];
      Hit h;
      bool hit, occ;
      if (path == 0) {
        hit = embree.intersect(r, h);
        occ = embree.occluded(rays[i]);
      } else {
        hit = batch[i].tmax < rays[i].tmax;
        h = batch_hits[i];
        occ = batch_occ[i] == 1;
      }
      const Hit& b = ref.hits[i];
      if (hit == b.valid() && (!hit || std::fabs(h.t - b.t) <= 1e-4f * std::fabs(b.t) + 1e-30f) && occ == b.valid()) {
        ++agree;
        agree_general += i < kGeneralRays ? 1 : 0;
      }
    }
    const char* what = path == 0 ? "single rays" : "batches";
    const double fraction = static_cast<double>(agree) / static_cast<double>(rays.size());
    std::printf("%s, %s: %zu of %zu rays agree with brute force (%.3f%%); %zu of the first %zu (camera, random, axis-parallel, inside)\n",
                embree.name().c_str(), what, agree, rays.size(), 100 * fraction, agree_general, kGeneralRays);
    EXPECT_EQ(agree_general, kGeneralRays) << embree.name() << ", " << what;
    const double edge_fraction = static_cast<double>(agree - agree_general) / static_cast<double>(rays.size() - kGeneralRays);
    EXPECT_GE(edge_fraction, 0.8) << embree.name() << ", " << what << ", on " << view.triangle_count() << " triangles";
  }
}

TEST(EmbreeConformance, AgreesWithBruteForceAndRefitsAtLowQuality) {
  MarblesParams p;
  p.marbles = 16;
  p.frames = 12;
  const Scene s = make_marbles(p);
  auto medium = make_accel("embree");
  auto low = make_accel("embree-low");
  ASSERT_TRUE(low->supports_refit());
  ASSERT_FALSE(medium->supports_refit()) << "Embree above low quality silently rebuilds on refit";
  low->build(FrameData(s, 0).view(), BuildConfig{});
  for (std::size_t f : {std::size_t{0}, std::size_t{6}, std::size_t{11}}) {
    const FrameData data(s, f);
    const std::vector<Ray> rays = conformance_rays(data.view(), s.camera, 5 + f);
    const Reference ref = brute_reference(data.view(), rays);
    medium->build(data.view(), BuildConfig{});
    expect_embree_agrees(*medium, data.view(), rays, ref);
    for (std::size_t g = 1; g <= f; ++g) low->refit(FrameData(s, g).view());
    if (f > 0) expect_embree_agrees(*low, data.view(), rays, ref);
    low->build(FrameData(s, 0).view(), BuildConfig{});
  }
}

}  // namespace
}  // namespace atracer::test
#endif
