// The renderer: bit-identical images for any thread count, the same image from
// every structure, shading that depends on the light and shadows.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "atracer/accel/accel.h"
#include "atracer/render/renderer.h"
#include "atracer/scene/catalog.h"
#include "atracer/scene/procedural.h"
#include "test_util.h"

namespace atracer::test {
namespace {

RenderResult render_scene(const Scene& s, std::size_t frame, const std::string& structure, unsigned threads,
                          unsigned tile = 16, unsigned w = 160, unsigned h = 120) {
  const FrameData f(s, frame);
  auto accel = make_accel(structure);
  accel->build(f.view(), BuildConfig{});
  RenderSettings rs;
  rs.width = w;
  rs.height = h;
  rs.threads = threads;
  rs.tile = tile;
  const RenderContext ctx(*accel, s, f.view(), s.camera_at(frame));
  return render(ctx, RaycastIntegrator{}, rs);
}

TEST(Render, ImagesAreBitIdenticalForOneTwoAndThreeThreads) {
  MarblesParams p;
  p.frames = 20;
  const Scene s = make_marbles(p);
  const RenderResult one = render_scene(s, 15, "bvh", 1);
  const RenderResult two = render_scene(s, 15, "bvh", 2);
  const RenderResult three = render_scene(s, 15, "bvh", 3, 7);
  EXPECT_EQ(one.image.rgb, two.image.rgb);
  EXPECT_EQ(one.image.rgb, three.image.rgb);
  EXPECT_EQ(one.stats.rays, two.stats.rays);
  EXPECT_EQ(one.stats.nodes_visited, three.stats.nodes_visited);
}

TEST(Render, WooddollIsBitIdenticalForOneAndTwoThreads) {
  ATRACER_REQUIRE_SHARED_SCENES();
  const Scene s = Catalog::builtin().load("wooddoll", shared_scenes());
  EXPECT_EQ(render_scene(s, 7, "bvh", 1, 16, 256, 256).image.rgb, render_scene(s, 7, "bvh", 2, 16, 256, 256).image.rgb);
}

TEST(Render, EveryStructureRendersTheSameImageAsBruteForce) {
  MarblesParams p;
  p.marbles = 10;
  p.frames = 5;
  const Scene s = make_marbles(p);
  const RenderResult ref = render_scene(s, 4, "brute", 2, 16, 96, 72);
  for (const auto& name : accel_names()) {
    const RenderResult r = render_scene(s, 4, name, 2, 16, 96, 72);
    std::size_t differ = 0;
    for (std::size_t i = 0; i < r.image.rgb.size(); i += 3)
      differ += r.image.rgb[i] != ref.image.rgb[i] || r.image.rgb[i + 1] != ref.image.rgb[i + 1] ||
                r.image.rgb[i + 2] != ref.image.rgb[i + 2];
    EXPECT_EQ(differ, 0u) << name;
  }
}

/// Renders `frame` of a real scene with every structure and compares each
/// image with the BVH's (itself checked against brute force by the conformance
/// test): at least 99.9% of pixels identical; prints how many differ. Embree
/// is printed only: its watertight triangle test gives slightly different
/// barycentrics, which high-frequency textures turn into other texels.
void expect_structures_render_alike(const Scene& s, std::size_t frame) {
  const RenderResult ref = render_scene(s, frame, "bvh", 2, 16, 200, 150);
  for (const auto& name : accel_names()) {
    if (name == "brute" || name == "bvh") continue;
    const RenderResult r = render_scene(s, frame, name, 2, 16, 200, 150);
    std::size_t differ = 0;
    const std::size_t pixels = r.image.rgb.size() / 3;
    for (std::size_t i = 0; i < pixels; ++i)
      differ += !std::equal(&r.image.rgb[3 * i], &r.image.rgb[3 * i + 3], &ref.image.rgb[3 * i]);
    std::printf("%s frame %zu, %s: %zu of %zu pixels differ from bvh\n", s.name.c_str(), frame, name.c_str(), differ, pixels);
    if (name.rfind("embree", 0) != 0) {
      EXPECT_LE(differ, pixels / 1000) << name << " on " << s.name;
    }
  }
}

TEST(Render, EveryStructureRendersRealFramesAlike) {
  ATRACER_REQUIRE_SHARED_SCENES();
  expect_structures_render_alike(Catalog::builtin().load("kitchen", shared_scenes()), 400);
  expect_structures_render_alike(Catalog::builtin().load("robots", shared_scenes()), 300);
  expect_structures_render_alike(Catalog::builtin().load("exploding-dragon", shared_scenes()), 8);
}

TEST(Render, LambertShadingAndShadowRaysMatchHandComputedValues) {
  // A floor at y = 0 and a quad at y = 1 over x, z in [-1, 1]; the light straight above.
  const std::vector<Triangle> t = {{{-5, 0, -5}, {5, 0, 5}, {5, 0, -5}}, {{-5, 0, -5}, {-5, 0, 5}, {5, 0, 5}},
                                   {{-1, 1, -1}, {1, 1, 1}, {1, 1, -1}}, {{-1, 1, -1}, {-1, 1, 1}, {1, 1, 1}}};
  Scene s = scene_from_triangles(t, "shadow");
  s.light.position = {0, 10, 0};
  const FrameData f(s, 0);
  auto accel = make_accel("bvh");
  accel->build(f.view(), BuildConfig{});
  const RenderContext ctx(*accel, s, f.view(), s.camera);
  const RaycastIntegrator ray_cast;
  const float albedo = s.materials[0].diffuse.x, ambient = 0.15f;
  TraversalStats stats;
  Rng rng(1);
  // Under the quad: in shadow, ambient only. Rays stay below y = 1, so they reach the floor.
  const Vec3 shadowed = ray_cast.radiance(ctx, {{4, 0.5f, 0}, 0, Vec3{0, 0, 0} - Vec3{4, 0.5f, 0}, kInfinity}, rng, &stats);
  EXPECT_NEAR(shadowed.x, albedo * ambient, 1e-5f);
  // Outside it: lit, cos = 10 / sqrt(10^2 + 2.5^2).
  const Vec3 lit = ray_cast.radiance(ctx, {{4, 0.5f, 0}, 0, Vec3{2.5f, 0, 0} - Vec3{4, 0.5f, 0}, kInfinity}, rng, &stats);
  const float cos_l = 10.0f / std::sqrt(100.0f + 6.25f);
  EXPECT_NEAR(lit.x, albedo * (ambient + (1 - ambient) * cos_l), 1e-4f);
  EXPECT_EQ(stats.rays, 4u) << "two camera rays, two shadow rays";
}

TEST(Render, TextureLookupAtKnownBarycentricsGivesTheExpectedTexel) {
  // A 4x2 texture of distinct texels on a triangle with uv (0,0), (1,0), (0,1).
  std::vector<Vec3> texels;
  texels.reserve(8);
  for (int i = 0; i < 8; ++i) texels.push_back({static_cast<float>(i) / 8.0f, 0.5f, 1.0f - static_cast<float>(i) / 8.0f});
  Scene s = scene_from_triangles({{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}}, "textured");
  Material m;
  m.diffuse_map = std::make_shared<const Texture>(4, 2, texels);
  s.materials.push_back(m);
  s.material_ids = {1};
  s.texcoords = {{0, 0}, {1, 0}, {0, 1}};
  s.texcoord_indices = {0, 1, 2};
  s.validate();
  // Barycentrics (u, v) = (0.625, 0.25): uv = 0.625 (1,0) + 0.25 (0,1) = (0.625, 0.25)
  // -> texel column 2 (centre 0.625), bottom row (v = 0.25 is the centre of row 1 from the top).
  const Vec3 c = albedo_at(s, Hit{1.0f, 0, 0.625f, 0.25f});
  EXPECT_NEAR(c.x, texels[4 + 2].x, 1e-6f);
  EXPECT_NEAR(c.z, texels[4 + 2].z, 1e-6f);
  // Halfway between two texel centres blends them equally.
  const Vec3 b = albedo_at(s, Hit{1.0f, 0, 0.5f, 0.25f});
  EXPECT_NEAR(b.x, 0.5f * (texels[5].x + texels[6].x), 1e-6f);
  // Untextured material: its colour.
  s.material_ids = {0};
  EXPECT_EQ(albedo_at(s, Hit{1.0f, 0, 0.3f, 0.3f}), s.materials[0].diffuse);
}

TEST(Render, CameraRaysCoverTheImagePlane) {
  const Camera c{{0, 0, 5}, {0, 0, 0}, {0, 1, 0}, 90};
  const PinholeCamera cam(c, 100, 50);
  const Ray centre = cam.ray(50, 25);
  EXPECT_NEAR(centre.dir.x, 0, 1e-6f);
  EXPECT_NEAR(centre.dir.y, 0, 1e-6f);
  EXPECT_LT(centre.dir.z, 0);
  const Ray top_left = cam.ray(0, 0);
  EXPECT_LT(top_left.dir.x, 0);
  EXPECT_GT(top_left.dir.y, 0);
  EXPECT_NEAR(top_left.dir.y / -top_left.dir.z, 1.0f, 1e-5f) << "90 degrees vertical: tan(45) = 1";
  EXPECT_NEAR(top_left.dir.x / top_left.dir.z, 2.0f, 1e-5f) << "aspect 2:1";
}

TEST(Render, RejectsBadSettings) {
  RenderSettings s;
  s.width = 0;
  EXPECT_THROW(s.validate(), Error);
  s = {};
  s.threads = 0;
  EXPECT_THROW(s.validate(), Error);
  s = {};
  s.width = 100000;
  EXPECT_THROW(s.validate(), Error);
}

TEST(Exr, WritesLinearRadianceAtomicallyAndReadsItBack) {
  ASSERT_TRUE(exr_available()) << "libtinyexr-dev comes with scripts/setup.sh";
  const std::string dir = temp_dir("exr");
  const std::vector<Vec3> px = {{0.0f, 0.5f, 1.0f}, {2.5f, 10.0f, 0.001f}, {1e3f, 0.25f, 3.0f}, {0, 0, 0}, {1, 1, 1}, {7, 8, 9}};
  write_exr(dir + "/a.exr", 3, 2, px);
  EXPECT_FALSE(std::filesystem::exists(dir + "/a.exr.tmp"));
  unsigned w = 0, h = 0;
  const std::vector<Vec3> back = read_exr(dir + "/a.exr", w, h);
  EXPECT_EQ(w, 3u);
  EXPECT_EQ(h, 2u);
  EXPECT_EQ(back, px) << "32-bit float, values above 1 kept";
  EXPECT_THROW(write_exr(dir + "/b.exr", 4, 4, px), Error);
}

TEST(Png, WritesAtomicallyAndReadsBack) {
  const std::string dir = temp_dir("png");
  Image img(3, 2);
  for (std::size_t i = 0; i < img.rgb.size(); ++i) img.rgb[i] = static_cast<std::uint8_t>(i * 13);
  write_png(dir + "/a.png", img);
  EXPECT_FALSE(std::filesystem::exists(dir + "/a.png.tmp"));
  const Image back = read_image(dir + "/a.png");
  EXPECT_EQ(back.width, 3u);
  EXPECT_EQ(back.rgb, img.rgb);
  EXPECT_THROW(write_png(dir + "/no/such/dir/a.png", img), Error);
}

}  // namespace
}  // namespace atracer::test
