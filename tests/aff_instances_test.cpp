// AFF scenes know their objects (scene/aff_instances.h): every animated
// transform is an instance, the rest one still mesh, `tpa` triangles a
// deforming mesh, and a part file included under several transforms one
// shared mesh. Traced through InstancedAccel with every structure as the
// bottom level, each frame answers as brute force on the flattened soup
// (single rays, batches, any hit, refits, watertight); so do the first 50
// frames of BART's robots and a frame of the kitchen.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "atracer/accel/accel.h"
#include "atracer/accel/two_level/instanced_accel.h"
#include "atracer/render/renderer.h"
#include "atracer/scene/aff_loader.h"
#include "atracer/scene/scene_request.h"
#include "atracer/util/rng.h"
#include "test_util.h"
#include "two_level_util.h"

namespace atracer::test {
namespace {

// A part (a tetrahedron under an identity `xs`), included three times: under
// a spinning transform inside a non-uniform scale (a sheared instance),
// under a hopping one inside a mirror, and under a sliding one through a
// scale of its own (other positions: another mesh). The still part is a
// floor, a triangle under a static `xs`, one under a transform without
// keyframes and one after all the others (so the instances reorder the
// soup); the slider also holds a `tpa` triangle (two keys).
std::string write_scene(const std::string& dir) {
  write_text(dir + "/part.aff", R"(xs 1 1 1  0 0 1 0  0 0 0
{
m vertices 4
0 0 0
1 0 0
0 1 0
0 0 1
triangles 4
0 2 1
0 1 3
0 3 2
1 2 3
}
)");
  write_text(dir + "/scene.aff", R"(a 0 1 5
v from 0 0 12 at 0 0 0 up 0 1 0 angle 45 hither 0.1 resolution 64 64
l 5 5 5
f 1 1 1 1 0 0 0 1
p 4
-4 -3 -4
4 -3 -4
4 -3 4
-4 -3 4
xs 2 0.5 1  1 0 0 30  0 2 -2
{ p 3  0 0 0  1 0 0  0 1 0 }
x ghost { p 3  -3 0 0  -2 0 0  -3 1 0 }
xs 1 3 1  0 0 1 0  -2 0 0
{ x spin { i 0 part.aff } }
xs -1 1 1  0 0 1 0  2 0 0
{ x hop { i 0 part.aff } }
x slide
{
  xs 0.5 2 1  0 1 0 30  0 0 1 { i 0 part.aff }
  tpa 2
  0
  0 0 0 0 0 1
  1 0 0 0 0 1
  0 1 0 0 0 1
  1
  0 0 1 1 0 0
  1 1 1 1 0 0
  0 1 1 1 0 0
}
p 3  3 3 3  2 3 3  3 2 3
k spin
{
  rot 4
  -1  0 0 1 0   0 0 0
   0  0 0 1 0   0 0 0
   1  0 0 1 120 0 0 0
   2  0 0 1 120 0 0 0
}
k hop
{
  transl 4
  -1  0 0 0  0 0 0
   0  0 0 0  0 0 0
   1  0 2 0  0 0 0
   2  0 2 0  0 0 0
}
k slide
{
  transl 4
  -1  0 0 0  0 0 0
   0  0 0 0  0 0 0
   1  1 0 -1  0 0 0
   2  1 0 -1  0 0 0
  rot 4
  -1  1 0 0 0   0 0 0
   0  1 0 0 0   0 0 0
   1  1 0 0 -60 0 0 0
   2  1 0 0 -60 0 0 0
}
)");
  return dir + "/scene.aff";
}

TEST(AffInstances, TransformsBecomeInstancesOfSharedMeshes) {
  const Scene scene = load_aff(write_scene(temp_dir("aff_instances")));
  ASSERT_TRUE(scene.instancing);
  const Instancing& inst = *scene.instancing;
  // still (5 triangles), the part (spin and hop), the slider's part, its tpa.
  ASSERT_EQ(inst.instances.size(), 5u);
  ASSERT_EQ(inst.meshes.size(), 4u);
  EXPECT_EQ(inst.instances[1].mesh, inst.instances[2].mesh) << "the part under spin and hop is one mesh";
  EXPECT_NE(inst.instances[3].mesh, inst.instances[1].mesh) << "the slider's part is scaled: other positions";
  EXPECT_EQ(inst.meshes[inst.instances[0].mesh].triangle_count(), 5u);
  EXPECT_FALSE(inst.mesh_deforms(inst.instances[0].mesh));
  EXPECT_TRUE(inst.mesh_deforms(inst.instances[4].mesh)) << "tpa triangles deform";
  EXPECT_EQ(inst.unique_triangles(), 5u + 4 + 4 + 1);
  EXPECT_EQ(inst.instanced_triangles(), scene.triangle_count());
  EXPECT_FALSE(inst.soup_triangle.empty()) << "the last still triangle comes after the moving ones";
  std::vector<Affine> t;
  inst.transforms(2, t);
  ASSERT_EQ(t.size(), 5u);
  EXPECT_LT(t[2].determinant(), 0.0f) << "hop is mirrored";
  const Vec3 x = t[1].vector({1, 0, 0}), y = t[1].vector({0, 1, 0});
  EXPECT_GT(std::fabs(dot(x, y)), 0.1f) << "spin inside a non-uniform scale is sheared";
  // --flatten: the soup alone.
  SceneRequest r;
  r.path = scene.name;
  r.load.flatten = true;
  EXPECT_FALSE(load_scene(r).instancing);
  // One still mesh and nothing else stays a soup.
  const std::string dir = temp_dir("aff_instances_still");
  write_text(dir + "/still.aff", "xs 2 1 1  0 0 1 45  0 0 0\n{ p 3  0 0 0  1 0 0  0 1 0 }\np 3  0 0 1  1 0 1  0 1 1\n");
  EXPECT_FALSE(load_aff(dir + "/still.aff").instancing);
}

// An animated transform that scales from nothing (a key of scale 0) cannot
// take rays into its space at that frame: the scene stays a soup.
// A mesh built once for the animation (a static mesh, whose instances move
// rigidly) takes spatial splits by default (BuildQuality::automatic); a
// deforming one, rebuilt or refitted every frame, object splits; --quality
// medium or high says it for every mesh. (Each answers as brute force on the
// soup: AffBottomLevel below builds with the default.)
TEST(AffInstances, StaticMeshesTakeSpatialSplitsUnlessTheQualitySaysOtherwise) {
  const Scene scene = load_aff(write_scene(temp_dir("aff_instances_quality")));
  const Instancing& inst = *scene.instancing;
  const FrameData f0(scene, 0), f1(scene, 1);
  for (const char* bottom : {"bvh", "bvh8", "sbvh"}) {
    InstancedAccel accel(scene.instancing, bottom);
    for (const BuildQuality q : {BuildQuality::automatic, BuildQuality::medium, BuildQuality::high}) {
      BuildConfig c;
      c.quality = q;
      build_structure(accel, f0.view(), c);
      accel.refit(f1.view());
      for (std::size_t m = 0; m < inst.meshes.size(); ++m) {
        const BuildQuality want = q == BuildQuality::automatic ? (inst.mesh_deforms(m) ? BuildQuality::medium : BuildQuality::high) : q;
        EXPECT_EQ(accel.levels().mesh(m).tree_quality(), want) << bottom << " " << build_quality_name(q) << " mesh " << m;
      }
    }
    EXPECT_EQ(accel.take_mesh_counts().first, 3u * 4u) << "another quality builds every mesh again";
  }
}

TEST(AffInstances, ATransformThatCannotBeInvertedKeepsTheSoup) {
  const std::string dir = temp_dir("aff_instances_grow");
  write_text(dir + "/grow.aff", R"(a 0 1 3
p 3  0 0 0  1 0 0  0 1 0
x grow { p 3  0 0 1  1 0 1  0 1 1 }
k grow
{
  scale 4
  -1  0 0 0  0 0 0
   0  0 0 0  0 0 0
   1  1 1 1  0 0 0
   2  1 1 1  0 0 0
}
)");
  const Scene s = load_aff(dir + "/grow.aff");
  EXPECT_FALSE(s.instancing);
  EXPECT_EQ(s.frame_count(), 3u);
}

class AffBottomLevel : public ::testing::TestWithParam<std::string> {};

TEST_P(AffBottomLevel, EveryFrameAnswersAsBruteForceOnTheSoup) {
  const Scene scene = load_aff(write_scene(temp_dir("aff_instances_" + GetParam())));
  const std::vector<std::uint32_t> owner = instance_owners(*scene.instancing);
  auto owner_of = [&](std::uint32_t prim) { return owner[prim]; };
  for (const bool watertight : {false, true}) {
    InstancedAccel accel(scene.instancing, GetParam());
    BuildConfig config;
    config.watertight = watertight;
    SoupCounts single, batch;
    for (std::size_t f = 0; f < scene.frame_count(); ++f) {
      const FrameData frame(scene, f);
      if (f % 3 == 0) build_structure(accel, frame.view(), config);
      else accel.refit(frame.view());
      const std::vector<Ray> rays = test_rays(sanitized_scale(400, 4), 60 + f);
      compare_with_soup(accel, frame.view(), rays, owner_of, single);
      compare_batch_with_soup(accel, frame.view(), rays, owner_of, batch);
    }
    for (const SoupCounts& c : {single, batch}) {
      EXPECT_GT(c.hits, c.compared / 5) << GetParam();
      EXPECT_LE(c.other, allowed_other(c.compared)) << GetParam() << (watertight ? " watertight: " : ": ") << c.other << " of " << c.compared;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(All, AffBottomLevel, ::testing::ValuesIn(bottom_levels()), structure_param_name);

/// Camera rays through random pixels of the frame's camera.
std::vector<Ray> camera_rays(const Scene& scene, std::size_t frame, std::size_t n, std::uint64_t seed) {
  const PinholeCamera cam(scene.camera_at(frame), 64, 64);
  Rng rng(seed);
  std::vector<Ray> rays;
  for (std::size_t i = 0; i < n; ++i) rays.push_back(cam.ray(64 * rng.uniform(), 64 * rng.uniform()));
  return rays;
}

/// The catalog scene `name`'s frames `frames`, traced with `structure` (built
/// every `rebuild` frames, refitted between) through its two levels and by
/// brute force on its soup.
void compare_catalog_scene(const std::string& name, std::size_t last, std::size_t step, const std::string& structure,
                           std::size_t rebuild, std::size_t rays_per_frame) {
  SCOPED_TRACE(name + " " + structure);
  SceneRequest r;
  r.name = name;
  r.frames = FrameRange{0, last};
  const Scene scene = load_scene(r);
  ASSERT_TRUE(scene.instancing) << name;
  const std::vector<std::uint32_t> owner = instance_owners(*scene.instancing);
  auto owner_of = [&](std::uint32_t prim) { return owner[prim]; };
  const std::unique_ptr<Accel> made = make_scene_accel(scene, structure);
  auto* two = dynamic_cast<TwoLevelAccel*>(made.get());
  ASSERT_NE(two, nullptr) << structure << " is two levels over the scene's instances";
  Accel& accel = *made;
  SoupCounts single, batch;
  for (std::size_t f = 0; f <= last; f += step) {
    const FrameData frame(scene, f);
    if (f % rebuild == 0) build_structure(accel, frame.view(), BuildConfig{});
    else accel.refit(frame.view());
    const std::vector<Ray> rays = camera_rays(scene, f, rays_per_frame, 90 + f);
    compare_with_soup(accel, frame.view(), rays, owner_of, single);
    compare_batch_with_soup(accel, frame.view(), rays, owner_of, batch);
  }
  for (const SoupCounts& c : {single, batch}) {
    EXPECT_GT(c.hits, c.compared / 2) << name << " " << structure;
    EXPECT_LE(c.other, allowed_other(c.compared)) << name << " " << structure << ": " << c.other << " of " << c.compared;
  }
}

// BART's robots: 10 robots of 22 part files under 19 animated transforms
// each, over a still city. The part files are shared meshes, and the first
// 50 frames answer as the soup with bvh8 built every 10 frames (refitted
// between); a few other bottom levels at frames 0, 24 and 48.
TEST(AffInstances, RobotsFirstFiftyFramesAnswerAsTheirSoup) {
  ATRACER_REQUIRE_SHARED_SCENES();
  SceneRequest r;
  r.name = "robots";
  const Scene scene = load_scene(r);
  ASSERT_TRUE(scene.instancing);
  EXPECT_LT(scene.instancing->meshes.size(), scene.instancing->instances.size() / 4) << "the robots share their part files";
  EXPECT_LT(scene.instancing->unique_triangles(), scene.triangle_count() / 2);
  compare_catalog_scene("robots", 49, 1, "bvh8", 10, sanitized_scale(60, 6));
  for (const char* s : {"bih", "sbih2", "kdtree"}) compare_catalog_scene("robots", 48, 24, s, 1, sanitized_scale(150, 5));
}

#ifdef ATRACER_HAVE_EMBREE
// Embree's own two levels (rtcNewInstance) over the same meshes and
// instances: the generated scene at every quality (built, then refitted:
// embree-low refits its deforming meshes), and the robots' first frames.
TEST(AffInstances, EmbreesTwoLevelsAnswerAsTheSoup) {
  const Scene scene = load_aff(write_scene(temp_dir("aff_instances_embree")));
  const std::vector<std::uint32_t> owner = instance_owners(*scene.instancing);
  auto owner_of = [&](std::uint32_t prim) { return owner[prim]; };
  for (const char* name : {"embree", "embree-low", "embree-high"}) {
    const std::unique_ptr<Accel> made = make_scene_accel(scene, name);
    auto* two = dynamic_cast<TwoLevelAccel*>(made.get());
    ASSERT_NE(two, nullptr) << name;
    Accel* accel = made.get();
    SoupCounts single, batch;
    for (std::size_t f = 0; f < scene.frame_count(); ++f) {
      const FrameData frame(scene, f);
      if (f % 3 == 0) build_structure(*accel, frame.view(), BuildConfig{});
      else accel->refit(frame.view());
      // Every mesh at the first build, then only the deforming one: built
      // again at a build, refitted between by embree-low (the others rebuild).
      const bool low_refit = f % 3 != 0 && std::string(name) == "embree-low";
      EXPECT_EQ(two->take_mesh_counts(), (std::pair<std::size_t, std::size_t>{f == 0 ? 4u : low_refit ? 0u : 1u, low_refit ? 1u : 0u}))
          << name << " " << f;
      const std::vector<Ray> rays = test_rays(sanitized_scale(400, 4), 60 + f);
      compare_with_soup(*accel, frame.view(), rays, owner_of, single);
      compare_batch_with_soup(*accel, frame.view(), rays, owner_of, batch);
    }
    for (const SoupCounts& c : {single, batch}) {
      EXPECT_GT(c.hits, c.compared / 5) << name;
      EXPECT_LE(c.other, allowed_other(c.compared)) << name << ": " << c.other << " of " << c.compared;
    }
  }
  ATRACER_REQUIRE_SHARED_SCENES();
  compare_catalog_scene("robots", 9, 3, "embree-low", 5, sanitized_scale(100, 5));
}
#endif

// The kitchen: a still room, the toy car and its wheels (two wheel meshes
// shared by four wheels).
TEST(AffInstances, KitchenAnswersAsItsSoupWhileTheCarDrives) {
  ATRACER_REQUIRE_SHARED_SCENES();
  compare_catalog_scene("kitchen", 400, 200, "bvh", 1, sanitized_scale(200, 5));
}

}  // namespace
}  // namespace atracer::test
