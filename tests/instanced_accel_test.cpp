// Scenes that know their objects (Scene::instancing) traced through
// InstancedAccel, the animation layer's structure for them: the marbles and
// --animate rigid answer as brute force on their soup frame by frame, name
// each hit's instance, build static meshes once; the updater's mesh counts;
// --flatten; a soup that moved without its instances is refused.
// (TwoLevel itself against the instance loop: two_level_test.cpp.)
#include <gtest/gtest.h>

#include <cmath>
#include <utility>

#include "atracer/accel/accel.h"
#include "atracer/accel/two_level/instanced_accel.h"
#include "atracer/anim/updater.h"
#include "atracer/scene/instancing.h"
#include "atracer/scene/procedural.h"
#include "atracer/scene/scene_request.h"
#include "test_util.h"
#include "two_level_util.h"

namespace atracer::test {
namespace {

// The marbles know their objects: a static floor and box, and one sphere
// placed by 48 moving instances. Traced through InstancedAccel (the
// animation layer's structure for such a scene), each frame answers as brute
// force on the soup up to the transforms' rounding; a build keeps the static
// meshes' structures and a refit rebuilds only the top; a soup that moved
// without its instances is refused.
TEST(InstancedAccel, TracesTheMarblesAsTheirSoupAndKeepsTheStaticMeshes) {
  const Scene scene = make_marbles(MarblesParams{});
  ASSERT_TRUE(scene.instancing);
  const Instancing& inst = *scene.instancing;
  EXPECT_EQ(inst.meshes.size(), 2u);
  EXPECT_EQ(inst.instances.size(), 49u);
  EXPECT_EQ(inst.instanced_triangles(), scene.triangle_count());
  EXPECT_EQ(inst.unique_triangles(), 10 + (scene.triangle_count() - 10) / 48);
  InstancedAccel accel(scene.instancing, "bvh8");
  BuildConfig config;
  std::vector<Ray> rays = test_rays(sanitized_scale(1500, 5), 17);
  for (Ray& ray : rays) {  // towards the box the marbles fall in
    ray.org = ray.org * 0.5f + Vec3{0, 3, 0};
    ray.dir = Vec3{ray.dir.x * 0.3f, -std::fabs(ray.dir.y) - 1.0f, ray.dir.z * 0.3f};
  }
  const std::size_t sphere = (scene.triangle_count() - 10) / 48;
  auto marble_of = [&](std::uint32_t prim) { return prim < 10 ? 0u : static_cast<std::uint32_t>(1 + (prim - 10) / sphere); };
  SoupCounts counts;
  for (const std::size_t f : {0u, 1u, 30u, 59u}) {
    const FrameData frame(scene, f);
    if (f == 0 || f == 30) {
      build_structure(accel, frame.view(), config);
      EXPECT_EQ(accel.take_mesh_counts().first, f == 0 ? 2u : 0u) << "static meshes are built once";
    } else {
      accel.refit(frame.view());
      EXPECT_EQ(accel.take_mesh_counts(), (std::pair<std::size_t, std::size_t>{0, 0})) << "rigid instances cost only the top level";
    }
    EXPECT_GT(accel.sah_cost(), 1.0);
    compare_with_soup(accel, frame.view(), rays, marble_of, counts);
  }
  EXPECT_LE(counts.other, allowed_other(counts.compared)) << counts.other << " of " << counts.compared;
  // The soup moved (every vertex up by 1), the instances did not.
  const FrameData first(scene, 0);
  std::vector<Vec3> moved(first.view().positions.begin(), first.view().positions.end());
  for (Vec3& p : moved) p.y += 1.0f;
  Scene stale = scene;
  stale.frames = std::make_shared<StoredFrames>(std::vector<std::vector<Vec3>>(scene.frame_count(), moved));
  InstancedAccel other_accel(stale.instancing, "bvh");
  EXPECT_THROW(build_structure(other_accel, FrameData(stale, 0).view(), config), Error);
  // A view that names no frame cannot place the instances.
  EXPECT_THROW(build_structure(other_accel, SceneView{moved, scene.indices}, config), Error);
}

// --animate rigid knows its parts too: the still triangles and each part a
// mesh under one instance, in another order than the soup's
// (Instancing::soup_triangle). Each frame answers as brute force on the soup,
// and every hit's instance is the one whose triangles hold it.
TEST(InstancedAccel, TracesARigidAnimationAsItsSoupInTheSoupsTriangleNumbers) {
  const Scene scene = make_rigid(make_closed_mesh("torus", 16), 8, 3, 4);
  ASSERT_TRUE(scene.instancing);
  const Instancing& inst = *scene.instancing;
  EXPECT_GE(inst.instances.size(), 3u);
  EXPECT_FALSE(inst.soup_triangle.empty());
  const std::vector<std::uint32_t> owner = instance_owners(inst);
  InstancedAccel accel(scene.instancing, "sbih2");
  BuildConfig config;
  SoupCounts counts;
  for (std::size_t f = 0; f < scene.frame_count(); ++f) {
    const FrameData frame(scene, f);
    if (f % 3 == 0) build_structure(accel, frame.view(), config);
    else accel.refit(frame.view());
    std::vector<Ray> rays = test_rays(sanitized_scale(600, 3), 40 + f);
    for (Ray& ray : rays) ray.org = ray.org * 0.5f;
    compare_with_soup(accel, frame.view(), rays, [&](std::uint32_t prim) { return owner[prim]; }, counts);
  }
  EXPECT_GT(counts.hits, counts.compared / 10);
  EXPECT_LE(counts.other, allowed_other(counts.compared)) << counts.other << " of " << counts.compared;
}

// The updater's mesh counts (the stats file's meshes_built and
// meshes_refitted): two levels build the marbles' two meshes at the first
// frame and neither again (a build keeps the static floor; the sphere's
// instances only move), whether the policy builds or refits; the soup is
// one mesh, built or refitted.
TEST(InstancedAccel, TheUpdaterCountsTheMeshesItBuildsAndRefits) {
  const Scene scene = make_marbles(MarblesParams{});
  Scene flat = scene;
  flat.instancing.reset();
  for (const char* rebuild : {"1", "1000"}) {
    StructureUpdater two(scene, "bvh", BuildConfig{}, RebuildPolicy::parse(rebuild));
    StructureUpdater soup(flat, "bvh", BuildConfig{}, RebuildPolicy::parse(rebuild));
    for (std::size_t f = 0; f < 4; ++f) {
      const UpdateStats a = two.update(f), b = soup.update(f);
      EXPECT_EQ(a.rebuilt, b.rebuilt) << rebuild << " " << f;
      EXPECT_EQ(a.meshes_built, f == 0 ? 2u : 0u) << rebuild << " " << f;
      EXPECT_EQ(a.meshes_refitted, 0u) << rebuild << " " << f;
      EXPECT_EQ(b.meshes_built, b.rebuilt ? 1u : 0u) << rebuild << " " << f;
      EXPECT_EQ(b.meshes_refitted, b.rebuilt ? 0u : 1u) << rebuild << " " << f;
    }
  }
}

// --flatten wins over the instances an animation makes: --animate rigid
// after the catalog's scene, with the flag or without it.
TEST(InstancedAccel, FlattenDropsTheInstancesOfAnAnimationToo) {
  SceneRequest r;
  r.name = "marbles";
  r.animate = AnimationRequest::parse("rigid:4");
  EXPECT_TRUE(load_scene(r).instancing) << "--animate rigid knows its parts";
  r.load.flatten = true;
  EXPECT_FALSE(load_scene(r).instancing) << "--flatten --animate rigid";
  r.animate.reset();
  r.frames = FrameRange{2, 5};
  const Scene flat = load_scene(r);
  EXPECT_FALSE(flat.instancing);
  EXPECT_EQ(flat.frame_count(), 4u);
}

// A build with other settings builds every mesh again (and a refit in the
// same update adds to the counts the updater takes).
TEST(InstancedAccel, OtherSettingsBuildEveryMeshAgain) {
  const Scene scene = make_marbles(MarblesParams{});
  InstancedAccel accel(scene.instancing, "bih");
  const FrameData f0(scene, 0), f1(scene, 1);
  BuildConfig a, b;
  b.max_leaf = 4;
  b.leaf_layout = LeafLayout::index;
  build_structure(accel, f0.view(), a);
  EXPECT_EQ(accel.take_mesh_counts(), (std::pair<std::size_t, std::size_t>{2, 0}));
  build_structure(accel, f0.view(), a);
  EXPECT_EQ(accel.take_mesh_counts(), (std::pair<std::size_t, std::size_t>{0, 0}));
  build_structure(accel, f1.view(), b);
  accel.refit(f1.view());
  EXPECT_EQ(accel.take_mesh_counts(), (std::pair<std::size_t, std::size_t>{2, 0}));
  Ray ray{{0, 3, 6}, 0, {0, -0.4f, -1}, kInfinity};
  Hit h;
  auto brute = make_accel("brute");
  build_structure(*brute, f1.view(), a);
  Ray ray2 = ray;
  Hit h2;
  EXPECT_EQ(accel.intersect(ray, h), brute->intersect(ray2, h2));
  EXPECT_EQ(h.prim, h2.prim);
}

}  // namespace
}  // namespace atracer::test
