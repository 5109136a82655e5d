// The renderer: bit-identical images for any thread count, the same image from
// every structure, shading that depends on the light and shadows.
#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <memory>
#include <numbers>
#include <utility>
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/render/integrators.h"
#include "atracer/render/renderer.h"
#include "atracer/scene/aff_loader.h"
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

/// bvh8 traces the tile's 4x4 blocks as ray packets: still bit-identical.
TEST(Render, PacketImagesAreBitIdenticalForOneTwoAndThreeThreads) {
  MarblesParams p;
  p.frames = 20;
  const Scene s = make_marbles(p);
  const RenderResult one = render_scene(s, 15, "bvh8", 1);
  EXPECT_EQ(one.image.rgb, render_scene(s, 15, "bvh8", 2).image.rgb);
  EXPECT_EQ(one.image.rgb, render_scene(s, 15, "bvh8", 3).image.rgb);
}

/// An integrator's single-ray form, for comparison with its batch form.
class OneRayAtATime final : public Integrator {
 public:
  explicit OneRayAtATime(const Integrator& inner) : inner_(inner) {}
  std::string name() const override { return inner_.name(); }
  Vec3 radiance(const RenderContext& ctx, Ray ray, Rng& rng, TraversalStats* stats) const override {
    return inner_.radiance(ctx, ray, rng, stats);
  }
  bool uses_random() const override { return inner_.uses_random(); }

 private:
  const Integrator& inner_;
};

/// The raycast and AO integrators trace camera rays (and raycast its shadow
/// rays) as packets through the batch calls: the image is the one their
/// single-ray forms give, pixel for pixel, but where two triangles are hit at
/// exactly the same distance (a packet may meet them in another order), on a
/// real interior, an exploding mesh and generated scenes, with the packet
/// structure (bvh8), Embree's packets and the default loop (sbvh).
TEST(Render, PacketsRenderTheImageSingleRaysRender) {
  std::vector<std::pair<Scene, std::size_t>> scenes;
  MarblesParams p;
  p.frames = 5;
  scenes.emplace_back(make_marbles(p), 4);
  if (have_shared_scenes()) {
    if (!kSanitized) scenes.emplace_back(Catalog::builtin().load("kitchen", shared_scenes()), 400);  // its load alone is 8 s there
    scenes.emplace_back(Catalog::builtin().load("exploding-dragon", shared_scenes()), 8);
  } else {
    std::printf("PacketsRenderTheImageSingleRaysRender: no shared scenes, generated ones only\n");
  }
  IntegratorSettings ao;
  ao.ao_samples = 2;
  const std::unique_ptr<Integrator> integrators[] = {make_integrator("raycast"), make_integrator("ao", ao)};
  for (const auto& [scene, frame] : scenes) {
    const FrameData f(scene, frame);
    for (const char* name : {"bvh8", "sbvh", "embree"}) {
      std::unique_ptr<Accel> accel;
      try { accel = make_accel(name); } catch (const Error&) { continue; }  // a build without Embree
      accel->build(f.view(), BuildConfig{});
      const RenderContext ctx(*accel, scene, f.view(), scene.camera_at(frame));
      RenderSettings rs;
      rs.width = kSanitized ? 64 : 160;  // the same paths on fewer pixels under the sanitizers
      rs.height = kSanitized ? 48 : 120;
      rs.threads = 2;
      for (const auto& integrator : integrators) {
        const RenderResult packets = render(ctx, *integrator, rs);
        const RenderResult single = render(ctx, OneRayAtATime(*integrator), rs);
        std::size_t differ = 0;
        for (std::size_t i = 0; i < packets.linear.size(); ++i)
          differ += !(packets.linear[i].x == single.linear[i].x && packets.linear[i].y == single.linear[i].y &&
                      packets.linear[i].z == single.linear[i].z);
        std::printf("%s, %s, %s: %zu of %zu pixels differ between packets and single rays\n", scene.name.c_str(), name,
                    integrator->name().c_str(), differ, packets.linear.size());
        EXPECT_LE(differ, packets.linear.size() / 1000) << scene.name << " " << name << " " << integrator->name();
        EXPECT_EQ(packets.stats.rays, single.stats.rays) << scene.name << " " << name << " " << integrator->name();
      }
    }
  }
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
  // A quarter of the pixels under the sanitizers (the same paths, 4x faster).
  const unsigned w = kSanitized ? 100 : 200, h = kSanitized ? 75 : 150;
  const RenderResult ref = render_scene(s, frame, "bvh", 2, 16, w, h);
  for (const auto& name : accel_names()) {
    if (name == "brute" || name == "bvh") continue;
    const RenderResult r = render_scene(s, frame, name, 2, 16, w, h);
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

/// A museum-like AFF made here (the BART museum itself is checked elsewhere):
/// a room of `p` quads, a `pp` floor grid, a sculpture of 256 `tpa`
/// triangles that morph over their keys, cones and cylinders `c`, a sphere
/// `s`, a textured `tt` and a `ttp`, animated over 300 frames.
std::string museum_like_aff(const std::string& dir) {
  std::string a = "v from 0 3 9 at 0 1.5 0 up 0 1 0 angle 50 hither 0.1 resolution 64 64\nl 2 5 4\na 0 10 300\n";
  a += "f 0.8 0.8 0.7 1 0 0 0 1\n";
  a += "p 4 -6 0 -6 6 0 -6 6 6 -6 -6 6 -6\np 4 -6 0 -6 -6 6 -6 -6 6 6 -6 0 6\np 4 6 0 -6 6 0 6 6 6 6 6 6 -6\n";
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) {
      const int x = -6 + 2 * i, z = -6 + 2 * j;
      a += "pp 4 " + std::to_string(x) + " 0 " + std::to_string(z) + " 0 1 0 " + std::to_string(x) + " 0 " + std::to_string(z + 2) +
           " 0 1 0 " + std::to_string(x + 2) + " 0 " + std::to_string(z + 2) + " 0 1 0 " + std::to_string(x + 2) + " 0 " +
           std::to_string(z) + " 0 1 0\n";
    }
  a += "f 0.9 0.5 0.2 1 0 0 0 1\n";
  for (int i = 0; i < 16; ++i)
    for (int j = 0; j < 8; ++j)
      for (int half = 0; half < 2; ++half) {
        // A grid that bulges from a flat sheet (time 0) into a wave (time 5) and back (time 10).
        a += "tpa 3\n";
        for (int key = 0; key < 3; ++key) {
          a += std::to_string(5 * key) + "\n";
          const int corners[2][3][2] = {{{0, 0}, {1, 0}, {1, 1}}, {{0, 0}, {1, 1}, {0, 1}}};
          for (const auto& c : corners[half]) {
            const float u = static_cast<float>(i + c[0]) / 16.0f, w = static_cast<float>(j + c[1]) / 8.0f;
            const float bulge = key == 1 ? 0.4f * std::sin(2 * std::numbers::pi_v<float> * u) * std::sin(std::numbers::pi_v<float> * w) : 0.0f;
            char buf[160];
            std::snprintf(buf, sizeof buf, "%g %g %g 0 0 1\n", static_cast<double>(-2.0f + 4.0f * u), static_cast<double>(0.5f + 2.0f * w),
                          static_cast<double>(-1.0f + bulge));
            a += buf;
          }
        }
      }
  a += "f 0.3 0.5 0.9 1 0 0 0 1\nc 3 0 2 0.6 3 2 2 0\nc -3 0 2 0.4 -3 1.5 2 0.4\nc 0 0 3 -0.3 0 0.5 3 -0.3\ns 1.5 0.5 3 0.5\n";
  write_text(dir + "/tex.ppm", std::string("P6\n2 2\n255\n") + std::string("\xff\x00\x00\x00\xff\x00\x00\x00\xff\xff\xff\xff", 12));
  a += "tt tex.ppm -5 0.01 4 0 0 -4 0.01 4 1 0 -4 0.01 5 1 1\nttp tex.ppm -5 0.01 -4 0 1 0 0 0 -4 0.01 -4 0 1 0 2 0 -4 0.01 -3 0 1 0 2 2\n";
  write_text(dir + "/museum.aff", a);
  return dir + "/museum.aff";
}

TEST(Render, MuseumLikeAffAnimatesAndRendersAlikeWithEveryStructureAndBruteForce) {
  const std::string path = museum_like_aff(temp_dir("museum_like"));
  AffOptions o;
  o.tessellation = 12;
  const Scene s = load_aff(path, o);
  ASSERT_EQ(s.frame_count(), 300u);
  // 3 walls + 36 floor quads (2 triangles each), 256 tpa, cones 12 + 24 + 24, a sphere 2 * 12 * 5, tt, ttp.
  EXPECT_EQ(s.triangle_count(), 78u + 256u + 60u + 120u + 2u);
  EXPECT_TRUE(s.warnings.empty()) << s.warnings.front();
  // The sculpture morphs: frame 150 (t = 5.02) bulges, frames 0 and 299 are nearly flat.
  std::vector<Vec3> p0, p150, p299;
  s.frames->positions(0, p0);
  s.frames->positions(150, p150);
  s.frames->positions(299, p299);
  float bulge = 0;
  for (std::size_t v = 0; v < p0.size(); ++v) bulge = std::max(bulge, std::fabs(p150[v].z - p0[v].z));
  EXPECT_GT(bulge, 0.3f);
  for (std::size_t f = 0; f < s.frame_count(); f += 13) {
    std::vector<Vec3> p;
    s.frames->positions(f, p);
    for (const Vec3& v : p) ASSERT_TRUE(is_finite(v)) << "frame " << f;
  }
  for (const bool watertight : {false, true})
    for (const std::size_t frame : {std::size_t{0}, std::size_t{150}, std::size_t{299}}) {
      const FrameData f(s, frame);
      auto image = [&](const std::string& name) {
        auto accel = make_accel(name);
        BuildConfig c;
        c.watertight = watertight;
        build_structure(*accel, f.view(), c);
        RenderSettings rs;
        rs.width = 120;
        rs.height = 90;
        rs.threads = 2;
        const RenderContext ctx(*accel, s, f.view(), s.camera_at(frame));
        return render(ctx, RaycastIntegrator{}, rs).image;
      };
      const Image ref = image("brute");
      for (const auto& name : accel_names()) {
        if (name == "brute") continue;
        const Image im = image(name);
        std::size_t differ = 0;
        for (std::size_t i = 0; i < im.rgb.size(); i += 3) differ += !std::equal(&im.rgb[i], &im.rgb[i + 3], &ref.rgb[i]);
        // Ties (a ray through a shared edge hits both triangles at the same t)
        // may pick the other triangle; nothing else may differ. Embree's own test
        // gives other barycentrics in the last bits.
        const std::size_t allowed = name.rfind("embree", 0) == 0 ? im.rgb.size() / 3 / 50 : im.rgb.size() / 3 / 1000;
        EXPECT_LE(differ, allowed) << name << " frame " << frame << (watertight ? " watertight" : "");
      }
    }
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
  std::vector<unsigned char> rgb;
  std::vector<Vec3> texels;
  for (int i = 0; i < 8; ++i) {
    const int r = 32 * i, g = 128, b = 255 - 32 * i;
    rgb.insert(rgb.end(), {static_cast<unsigned char>(r), static_cast<unsigned char>(g), static_cast<unsigned char>(b)});
    texels.push_back(Vec3{static_cast<float>(r), static_cast<float>(g), static_cast<float>(b)} * (1.0f / 255.0f));
  }
  Scene s = scene_from_triangles({{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}}, "textured");
  Material m;
  m.diffuse_map = std::make_shared<const Texture>(4, 2, rgb);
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

// The table-driven sRGB encoder gives the pow-and-round definition's byte:
// at a stride through [0, 1], and at every float between two samples whose
// bytes differ, so each of the 255 steps is checked exactly where it falls.
TEST(Render, EncodeGivesTheReferenceByteAtEveryStep) {
  const auto at = [](std::uint32_t bits) { return std::bit_cast<float>(bits); };
  const std::uint32_t one = std::bit_cast<std::uint32_t>(1.0f);
  constexpr std::uint32_t kStride = 1021;
  std::size_t mismatches = 0, steps = 0;
  std::uint32_t prev = 0;
  for (std::uint32_t b = kStride;; b = std::min(b + kStride, one)) {
    const float c = at(b);
    mismatches += encode(c, ToneMap::Clamp) != encode_reference(c);
    if (encode_reference(at(prev)) != encode_reference(c)) {
      ++steps;
      for (std::uint32_t x = prev + 1; x < b; ++x) mismatches += encode(at(x), ToneMap::Clamp) != encode_reference(at(x));
    }
    prev = b;
    if (b == one) break;
  }
  EXPECT_EQ(mismatches, 0u);
  EXPECT_EQ(steps, 255u) << "every byte from 1 to 255 is reached in [0, 1]";
  EXPECT_EQ(encode(0.0f, ToneMap::Clamp), 0);
  EXPECT_EQ(encode(-1.0f, ToneMap::Clamp), 0);
  EXPECT_EQ(encode(std::nanf(""), ToneMap::Clamp), 0);
  EXPECT_EQ(encode(1.0f, ToneMap::Clamp), 255);
  EXPECT_EQ(encode(7.5f, ToneMap::Clamp), 255);
  EXPECT_EQ(encode(INFINITY, ToneMap::Clamp), 255);
  EXPECT_EQ(encode(0.5f, ToneMap::Clamp), 186) << "255 * 0.5^(1/2.2) = 186.07";
  for (const float x : {0.001f, 0.3f, 1.0f, 4.0f, 1e6f, 0.0f, -0.0f, -0.5f, -1.0f, -2.0f, INFINITY, -INFINITY, std::nanf("")})
    EXPECT_EQ(encode(x, ToneMap::Reinhard), encode_reference(x / (1.0f + x))) << x;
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
