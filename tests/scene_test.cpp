// Scenes: the real data's triangle counts (fo faces, quads), fixed fans,
// frame expansion, the catalog, procedural scenes and textures.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <utility>

#include "atracer/scene/catalog.h"
#include "atracer/scene/obj_loader.h"
#include "atracer/scene/procedural.h"
#include "atracer/scene/texture.h"
#include "atracer/util/rng.h"
#include "test_util.h"

namespace atracer::test {
namespace {

bool has_warning(const Scene& s, const std::string& what) {
  return std::any_of(s.warnings.begin(), s.warnings.end(), [&](const std::string& w) { return w.find(what) != std::string::npos; });
}

TEST(SharedScenes, WooddollHas6658TrianglesIn29FramesCountingFoFaces) {
  ATRACER_REQUIRE_SHARED_SCENES();
  const Scene s = Catalog::builtin().load("wooddoll", shared_scenes());
  EXPECT_EQ(s.triangle_count(), 6658u) << "a loader that ignores 'fo' faces sees 5378";
  EXPECT_EQ(s.frame_count(), 29u);
  EXPECT_EQ(s.vertex_count, 3747u);
  EXPECT_TRUE(has_warning(s, "wooddoll.mtl")) << "the missing material file is reported";
  // The animation moves: frame 14 differs from frame 0.
  const FrameData f0(s, 0), f14(s, 14);
  EXPECT_NE(f0.view().bounds(), f14.view().bounds());
}

TEST(SharedScenes, TriangleCountsOfTheStaticScenes) {
  ATRACER_REQUIRE_SHARED_SCENES();
  struct Expected { const char* name; std::size_t triangles, frames; };
  const Expected expected[] = {{"hand", 17135, 44},    {"toasters", 11141, 48}, {"bunny", 69451, 1},
                               {"sponza", 66454, 1},   {"dragon", 100000, 1},   {"armadillo", 50000, 1},
                               {"horse", 96966, 1},    {"exploding-dragon", 100000, 16}};
  for (const auto& e : expected) {
    const Scene s = Catalog::builtin().load(e.name, shared_scenes());
    EXPECT_EQ(s.triangle_count(), e.triangles) << e.name;
    EXPECT_EQ(s.frame_count(), e.frames) << e.name;
  }
}

TEST(SharedScenes, HandReportsItsMissingTexture) {
  ATRACER_REQUIRE_SHARED_SCENES();
  const Scene s = Catalog::builtin().load("hand", shared_scenes());
  EXPECT_TRUE(has_warning(s, "hand.ppm")) << "hand.mtl names hand.ppm, which is not in the data";
  EXPECT_GE(s.materials.size(), 4u) << "default + Preview, nails, skin";
}

TEST(ObjLoader, QuadsAndPolygonsSplitByAFixedFan) {
  const std::string dir = temp_dir("fan");
  // A quad and a pentagon; the fan is (0,k,k+1) whatever the positions.
  write_text(dir + "/a.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nv 3 0 0\nv 3 1 0\nv 2.5 2 0\nv 2 1 0\n"
                             "f 1 2 3 4\nfo 5 6 7 8 9\n");
  const Scene s = load_obj_sequence({dir + "/a.obj"});
  ASSERT_EQ(s.triangle_count(), 2u + 3u);
  const std::vector<std::uint32_t> expected = {0, 1, 2, 0, 2, 3, 4, 5, 6, 4, 6, 7, 4, 7, 8};
  EXPECT_EQ(s.indices, expected);
}

TEST(ObjLoader, NegativeIndicesAndTexcoords) {
  const std::string dir = temp_dir("neg");
  write_text(dir + "/a.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf -3/-3 -2/-2 -1/-1\n");
  const Scene s = load_obj_sequence({dir + "/a.obj"});
  EXPECT_EQ(s.indices, (std::vector<std::uint32_t>{0, 1, 2}));
  EXPECT_EQ(s.texcoord_indices, (std::vector<std::uint32_t>{0, 1, 2}));
}

TEST(ObjLoader, MaterialsFromMtl) {
  const std::string dir = temp_dir("mtl");
  write_text(dir + "/m.mtl", "newmtl red\nKd 0.9 0.1 0.1\nKs 0.5 0.5 0.5\nNs 32\nNi 1.5\nd 0.5\nillum 2\n");
  write_text(dir + "/a.obj", "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nusemtl red\nf 1 2 4\n");
  const Scene s = load_obj_sequence({dir + "/a.obj"});
  ASSERT_EQ(s.materials.size(), 2u);
  EXPECT_EQ(s.material_ids, (std::vector<std::uint32_t>{0, 1}));
  const Material& m = s.materials[1];
  EXPECT_EQ(m.name, "red");
  EXPECT_FLOAT_EQ(m.diffuse.x, 0.9f);
  EXPECT_FLOAT_EQ(m.specular.y, 0.5f);
  EXPECT_FLOAT_EQ(m.shininess, 32);
  EXPECT_FLOAT_EQ(m.ior, 1.5f);
  EXPECT_FLOAT_EQ(m.opacity, 0.5f);
  EXPECT_EQ(m.illum, 2);
  EXPECT_TRUE(s.warnings.empty());
}

TEST(FrameFiles, PatternGlobAndDirectory) {
  const std::string dir = temp_dir("frames");
  for (int i = 0; i < 3; ++i) {
    char name[64];
    std::snprintf(name, sizeof name, "%s/f_%02d.obj", dir.c_str(), i);
    write_text(name, "v 0 0 " + std::to_string(i) + "\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
  }
  write_text(dir + "/notes.txt", "not a frame");
  const auto by_pattern = expand_frame_files(dir + "/f_%02d.obj");
  const auto by_glob = expand_frame_files(dir + "/f_*.obj");
  const auto by_dir = expand_frame_files(dir);
  ASSERT_EQ(by_pattern.size(), 3u);
  EXPECT_EQ(by_pattern, by_glob);
  EXPECT_EQ(by_pattern, by_dir);
  EXPECT_NE(by_pattern[2].find("f_02.obj"), std::string::npos);
  const Scene s = load_scene_path(dir + "/f_%02d.obj");
  EXPECT_EQ(s.frame_count(), 3u);
  std::vector<Vec3> p;
  s.frames->positions(2, p);
  EXPECT_EQ(p[0].z, 2.0f);
}

TEST(FrameRange, ParsesInclusiveZeroBasedRanges) {
  const FrameRange r = FrameRange::parse("7:7");
  EXPECT_EQ(r.first, 7u);
  EXPECT_EQ(r.last, 7u);
  EXPECT_EQ(FrameRange::parse("2:10").last, 10u);
  EXPECT_THROW(FrameRange::parse("5:2"), Error);
  EXPECT_THROW(FrameRange::parse("-1:2"), Error);
  EXPECT_THROW(FrameRange::parse("a:b"), Error);
  // Found by fuzz_catalog: 30 digits made std::stoull throw std::out_of_range,
  // which escaped as a non-Error exception (a crash in the fuzzer, "error: stoull" in the CLI).
  expect_error([] { FrameRange::parse("0:299999999999999999999999999999"); },
               {"frame range '0:299999999999999999999999999999'", "frame 299999999999999999999999999999 is out of range"});
}

TEST(SelectFrames, RestrictsAnAnimation) {
  MarblesParams p;
  p.frames = 10;
  p.marbles = 3;
  const Scene full = make_marbles(p);
  const Scene part = select_frames(full, FrameRange{4, 6});
  EXPECT_EQ(part.frame_count(), 3u);
  std::vector<Vec3> a, b;
  full.frames->positions(5, a);
  part.frames->positions(1, b);
  EXPECT_EQ(a, b);
  EXPECT_THROW(select_frames(full, FrameRange{8, 10}), Error);
}

TEST(Catalog, BuiltinListsTheSharedScenesAndGenerators) {
  const auto names = Catalog::builtin().names();
  for (const char* n : {"marbles", "random", "wooddoll", "hand", "toasters", "bunny", "sponza", "exploding-dragon"})
    EXPECT_NE(std::find(names.begin(), names.end(), n), names.end()) << n;
}

TEST(Catalog, ParsesAnEntryWithCameraLightFramesAndParams) {
  const Catalog c = Catalog::parse(R"({"scenes": {"m": {"generator": "marbles", "params": {"marbles": 5, "frames": 12},
      "frames": "2:5", "camera": {"eye": [1, 2, 3], "look_at": [0, 0, 0], "fov": 30}, "light": {"position": [4, 5, 6]}}}})",
                                   "test");
  const Scene s = c.load("m", "");
  EXPECT_EQ(s.frame_count(), 4u);
  EXPECT_EQ(s.camera.eye, (Vec3{1, 2, 3}));
  EXPECT_EQ(s.camera.fov_y, 30.0f);
  EXPECT_EQ(s.light.position, (Vec3{4, 5, 6}));
}

TEST(Catalog, ResolvesPathsAgainstTheSceneRoot) {
  const std::string dir = temp_dir("root");
  std::filesystem::create_directories(dir + "/sub");
  write_text(dir + "/sub/t.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
  const Catalog c = Catalog::parse(R"({"scenes": {"t": {"path": "sub/t.obj"}}})", "test");
  EXPECT_EQ(c.load("t", dir).triangle_count(), 1u);
  EXPECT_THROW(c.load("t", dir + "/nowhere"), Error);
}

TEST(Procedural, MarblesAreDeterministicAndMove) {
  MarblesParams p;
  p.marbles = 8;
  p.frames = 20;
  const Scene a = make_marbles(p), b = make_marbles(p);
  std::vector<Vec3> pa, pb, p0;
  a.frames->positions(10, pa);
  b.frames->positions(10, pb);
  a.frames->positions(0, p0);
  EXPECT_EQ(pa, pb);
  EXPECT_NE(pa, p0);
  p.seed = 2;
  std::vector<Vec3> pc;
  make_marbles(p).frames->positions(10, pc);
  EXPECT_NE(pa, pc);
}

TEST(Procedural, RandomTrianglesScaleWithN) {
  for (std::size_t n : {1u, 100u, 50000u}) {
    const Scene s = make_random_triangles(n, 1);
    EXPECT_EQ(s.triangle_count(), n);
    const BBox b = FrameData(s, 0).view().bounds();
    EXPECT_GT(b.lo.x, -1.0f);
    EXPECT_LT(b.hi.x, 2.0f);
  }
}

TEST(Procedural, ExplodeSeparatesTrianglesAndKeepsFrameZero) {
  MarblesParams p;
  p.marbles = 2;
  p.frames = 1;
  const Scene base = make_marbles(p);
  const Scene e = make_explode(base, 10, 5);
  EXPECT_EQ(e.triangle_count(), base.triangle_count());
  EXPECT_EQ(e.vertex_count, 3 * base.triangle_count());
  const FrameData b0(base, 0), e0(e, 0), e9(e, 9);
  for (std::size_t i = 0; i < base.triangle_count(); ++i) {
    const Triangle x = b0.view().triangle(i), y = e0.view().triangle(i);
    EXPECT_NEAR(length(x.p0 - y.p0), 0.0f, 1e-5f);
  }
  // Every triangle keeps its shape (rigid pieces) and moves.
  for (std::size_t i = 0; i < base.triangle_count(); ++i) {
    const Triangle x = b0.view().triangle(i), y = e9.view().triangle(i);
    EXPECT_NEAR(length(x.p1 - x.p0), length(y.p1 - y.p0), 1e-3f);
    EXPECT_GT(length(x.centroid() - y.centroid()), 1e-3f);
  }
}

TEST(Procedural, RigidPartsKeepTheirShapeAndTheRestStaysStill) {
  const Scene base = make_random_triangles(3000, 8);
  const Scene r = make_rigid(base, 12, 4);
  EXPECT_EQ(r.triangle_count(), base.triangle_count());
  ASSERT_EQ(r.frame_count(), 12u);
  const FrameData b0(base, 0), r0(r, 0), r6(r, 6);
  std::size_t moved = 0;
  for (std::size_t i = 0; i < base.triangle_count(); ++i) {
    const Triangle a = b0.view().triangle(i), z = r0.view().triangle(i), m = r6.view().triangle(i);
    EXPECT_NEAR(length(a.p0 - z.p0), 0.0f, 1e-5f) << "frame 0 is the mesh";
    EXPECT_NEAR(length(m.p1 - m.p0), length(a.p1 - a.p0), 1e-4f) << "rigid";
    EXPECT_NEAR(length(m.p2 - m.p1), length(a.p2 - a.p1), 1e-4f);
    moved += length(m.centroid() - a.centroid()) > 1e-4f ? 1 : 0;
  }
  EXPECT_GT(moved, 0u);
  EXPECT_LT(moved, base.triangle_count() * 3 / 4) << "most of the mesh stays still";
  // Deterministic from the seed.
  std::vector<Vec3> x, y;
  make_rigid(base, 12, 4).frames->positions(6, x);
  r.frames->positions(6, y);
  EXPECT_EQ(x, y);
}

TEST(Procedural, DeformIsSmoothAndKeepsSharedVertices) {
  MarblesParams p;
  p.marbles = 4;
  p.frames = 1;
  const Scene base = make_marbles(p);
  const Scene d = make_deform(base, 20, 2);
  EXPECT_EQ(d.indices, base.indices) << "shared vertices stay shared";
  EXPECT_EQ(d.vertex_count, base.vertex_count);
  std::vector<Vec3> p0, p10, p11, rest;
  base.frames->positions(0, rest);
  d.frames->positions(0, p0);
  d.frames->positions(10, p10);
  d.frames->positions(11, p11);
  float max_move = 0, max_step = 0;
  for (std::size_t i = 0; i < rest.size(); ++i) {
    EXPECT_NEAR(length(p0[i] - rest[i]), 0.0f, 1e-5f);
    max_move = std::max(max_move, length(p10[i] - rest[i]));
    max_step = std::max(max_step, length(p11[i] - p10[i]));
  }
  EXPECT_GT(max_move, 0.01f) << "it deforms";
  EXPECT_LT(max_step, 0.5f * max_move) << "smoothly from frame to frame";
  EXPECT_THROW(make_animation(base, "melt", 4, 1), Error);
}

TEST(Texture, BilinearLookupAndTexelCentres) {
  // 2x2: top row red, green; bottom row blue, white.
  const Texture t(2, 2, {255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255});
  const Vec3 top_left = t.sample({0.25f, 0.75f});
  EXPECT_NEAR(top_left.x, 1.0f, 1e-6f);
  EXPECT_NEAR(top_left.y, 0.0f, 1e-6f);
  const Vec3 centre = t.sample({0.5f, 0.5f});
  EXPECT_NEAR(centre.x, 0.5f, 1e-6f);
  EXPECT_NEAR(centre.y, 0.5f, 1e-6f);
  EXPECT_NEAR(centre.z, 0.5f, 1e-6f);
  const Vec3 wrapped = t.sample({1.25f, -0.25f});  // repeats: same as (0.25, 0.75)
  EXPECT_NEAR(wrapped.x, 1.0f, 1e-5f);
}

TEST(Texture, WrappingMatchesTheModuloRuleEverywhere) {
  // sample() wraps texel columns and rows with compares; this is the bilinear
  // lookup with the modulo rule written out, which it must equal bit for bit
  // at the edges, past them, and at random coordinates (fixed seed).
  for (const auto& size : {std::pair{5, 3}, std::pair{1, 1}, std::pair{2, 7}, std::pair{64, 33}}) {
    const int w = size.first, h = size.second;  // (clang 14 lambdas cannot capture structured bindings)
    std::vector<unsigned char> rgb(static_cast<std::size_t>(w) * h * 3);
    Rng rng(0x7e47u);
    for (auto& b : rgb) b = static_cast<unsigned char>(rng.below(256));
    const Texture t(w, h, rgb);
    auto reference = [&](Vec2 uv) {
      auto repeat = [](float v) { const double r = double{v} - std::floor(double{v}); return r >= 1.0 ? 0.0 : r; };
      const float x = static_cast<float>(repeat(uv.x) * w) - 0.5f, y = static_cast<float>((1.0 - repeat(uv.y)) * h) - 0.5f;
      const float fx = std::floor(x), fy = std::floor(y);
      auto wrap = [](long i, int n) { const long m = i % n; return static_cast<int>(m < 0 ? m + n : m); };
      const long ix = static_cast<long>(fx), iy = static_cast<long>(fy);
      const int x0 = wrap(ix, w), x1 = wrap(ix + 1, w), y0 = wrap(iy, h), y1 = wrap(iy + 1, h);
      const float ax = x - fx, ay = y - fy;
      return (t.texel(x0, y0) * (1 - ax) + t.texel(x1, y0) * ax) * (1 - ay) +
             (t.texel(x0, y1) * (1 - ax) + t.texel(x1, y1) * ax) * ay;
    };
    std::vector<Vec2> uvs;
    for (const float a : {0.0f, 1.0f, -1.0f, 2.0f, std::nextafter(1.0f, 0.0f), std::nextafter(0.0f, 1.0f),
                          std::nextafter(0.0f, -1.0f), -1e-30f, 0.5f / static_cast<float>(w), 1.0f - 0.5f / static_cast<float>(h)})
      for (const float b : {0.0f, 1.0f, std::nextafter(1.0f, 0.0f), -1e-30f, 0.3f}) {
        uvs.push_back({a, b});
        uvs.push_back({b, a});
      }
    for (int i = 0; i < 2000; ++i) uvs.push_back({rng.uniform(-3.0f, 3.0f), rng.uniform(-3.0f, 3.0f)});
    for (const Vec2 uv : uvs) {
      const Vec3 got = t.sample(uv), want = reference(uv);
      EXPECT_TRUE(got.x == want.x && got.y == want.y && got.z == want.z) << w << "x" << h << " at " << uv.x << ", " << uv.y;
    }
  }
}

TEST(Texture, EveryByteBecomesTheFloatTheFloatTexelsHeld) {
  // Texels are kept as bytes; each channel must read back as byte * (1 / 255),
  // the float an earlier texture stored (images stay bit-identical), in its
  // own channel and at its own place.
  std::vector<unsigned char> rgb;
  for (int i = 0; i < 256; ++i)
    rgb.insert(rgb.end(), {static_cast<unsigned char>(i), static_cast<unsigned char>(255 - i), static_cast<unsigned char>(i * 7)});
  const Texture t(16, 16, rgb);
  for (int i = 0; i < 256; ++i) {
    const Vec3 c = t.texel(i % 16, i / 16);
    EXPECT_EQ(c.x, static_cast<float>(i) * (1.0f / 255.0f)) << i;
    EXPECT_EQ(c.y, static_cast<float>(255 - i) * (1.0f / 255.0f)) << i;
    EXPECT_EQ(c.z, static_cast<float>((i * 7) & 255) * (1.0f / 255.0f)) << i;
  }
  EXPECT_THROW(Texture(16, 15, rgb), Error);
  EXPECT_THROW(Texture(16, 16, std::vector<unsigned char>(rgb.begin(), rgb.end() - 1)), Error);
}

}  // namespace
}  // namespace atracer::test
