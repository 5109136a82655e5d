// BART AFF: the real scenes' counts over all frames, Kochanek-Bartels splines,
// transform hierarchies against hand-computed positions, and bad input.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <map>

#include "atracer/scene/aff_loader.h"
#include "atracer/scene/catalog.h"
#include "atracer/scene/spline.h"
#include "test_util.h"

namespace atracer::test {
namespace {


std::string aff(const std::string& dir, const std::string& name, const std::string& text) {
  std::string path = dir + "/" + name;
  write_text(path, text);
  return path;
}

void check_all_frames(const Scene& s, std::size_t triangles) {
  EXPECT_EQ(s.triangle_count(), triangles);
  ASSERT_EQ(s.frame_count(), 800u);
  ASSERT_EQ(s.frame_cameras.size(), 800u) << "the camera is animated";
  std::vector<Vec3> p, first;
  s.frames->positions(0, first);
  bool moved = false;
  for (std::size_t f = 0; f < s.frame_count(); ++f) {
    s.frames->positions(f, p);
    ASSERT_EQ(p.size(), s.vertex_count) << "frame " << f;
    for (const Vec3& v : p) ASSERT_TRUE(is_finite(v)) << "frame " << f;
    moved = moved || p != first;
  }
  EXPECT_TRUE(moved) << "something moves";
  EXPECT_EQ(s.triangle_count(), triangles) << "topology is fixed";
  EXPECT_NE(s.frame_cameras[0].eye, s.frame_cameras[400].eye);
}

TEST(BartScenes, KitchenHas110561TrianglesInEveryOne800Frames) {
  ATRACER_REQUIRE_SHARED_SCENES();
  const Scene s = load_aff(shared_scenes() + "/bart-kitchen/aff/kitchen.aff");
  check_all_frames(s, 110561);
  std::size_t textured = 0;
  for (const Material& m : s.materials) textured += m.diffuse_map ? 1 : 0;
  EXPECT_GE(textured, 5u) << "floor, wood, marble, garden ... textures load";
}

TEST(BartScenes, RobotsHas71708TrianglesInEveryOne800Frames) {
  ATRACER_REQUIRE_SHARED_SCENES();
  const Scene s = load_aff(shared_scenes() + "/bart-robots/aff/Robot.aff");
  check_all_frames(s, 71708);
}

TEST(BartScenes, CatalogNamesThem) {
  ATRACER_REQUIRE_SHARED_SCENES();
  EXPECT_EQ(Catalog::builtin().load("kitchen", shared_scenes()).triangle_count(), 110561u);
  EXPECT_EQ(Catalog::builtin().load("robots", shared_scenes()).triangle_count(), 71708u);
}

std::vector<KbKey<3>> keys_1d(std::initializer_list<std::pair<float, float>> tv, float tension, float continuity, float bias) {
  std::vector<KbKey<3>> k;
  for (const auto& [t, v] : tv) k.push_back({t, {v, 2 * v, -v}, tension, continuity, bias});
  return k;
}

TEST(KbSpline, PassesThroughItsInnerKeys) {
  const KbSpline<3> s(keys_1d({{-1, 5}, {0, 0}, {1, 1}, {2.5f, 3}, {3, -2}, {4, 0}}, 0.3f, -0.2f, 0.4f), "test");
  for (std::size_t i = 1; i + 1 < s.keys().size(); ++i) {
    const auto v = s.evaluate(s.keys()[i].time);
    EXPECT_NEAR(v[0], s.keys()[i].value[0], 1e-6f) << "key " << i;
    EXPECT_NEAR(v[1], s.keys()[i].value[1], 1e-6f);
  }
  // Clamped outside [t_1, t_{n-2}].
  EXPECT_EQ(s.evaluate(-5)[0], 0.0f);
  EXPECT_EQ(s.evaluate(10)[0], -2.0f);
}

TEST(KbSpline, TangentsFollowTheKochanekBartelsFormula) {
  const float T = 0.5f, C = -0.5f, B = 0.25f;
  const KbSpline<3> s(keys_1d({{0, 0}, {1, 1}, {2, 3}, {3, 4}}, T, C, B), "test");
  // Key 1: P0 = 0, P1 = 1, P2 = 3.
  const float out = (1 - T) * (1 + C) * (1 + B) / 2 * (1 - 0) + (1 - T) * (1 - C) * (1 - B) / 2 * (3 - 1);
  const float in = (1 - T) * (1 - C) * (1 + B) / 2 * (1 - 0) + (1 - T) * (1 + C) * (1 - B) / 2 * (3 - 1);
  EXPECT_NEAR(s.outgoing_tangent(1)[0], out, 1e-6f);
  EXPECT_NEAR(s.incoming_tangent(1)[0], in, 1e-6f);
  EXPECT_NEAR(out, 0.71875f, 1e-6f);
  // With even spacing the curve leaves key 1 with slope `out` and reaches key 2 with the incoming tangent there.
  // Second-order one-sided differences: the curve may have a kink at a key.
  const float h = 1e-2f;
  auto f = [&](float t) { return s.evaluate(t)[0]; };
  EXPECT_NEAR((-3 * f(1) + 4 * f(1 + h) - f(1 + 2 * h)) / (2 * h), out, 1e-3f);
  const float in2 = (1 - T) * (1 - C) * (1 + B) / 2 * (3 - 1) + (1 - T) * (1 + C) * (1 - B) / 2 * (4 - 3);
  EXPECT_NEAR((3 * f(2) - 4 * f(2 - h) + f(2 - 2 * h)) / (2 * h), in2, 1e-3f);
  // Tension 1 gives zero tangents.
  const KbSpline<3> tight(keys_1d({{0, 0}, {1, 1}, {2, 3}, {3, 4}}, 1, 0, 0), "test");
  EXPECT_EQ(tight.outgoing_tangent(1)[0], 0.0f);
}

TEST(KbSpline, NeedsFourKeys) {
  expect_error([] { KbSpline<3>(keys_1d({{0, 1}}, 0, 0, 0), "track x"); }, {"track x", "at least 4 keys", "got 1"});
}

TEST(Aff, HierarchyMatchesHandComputedPositions) {
  const std::string dir = temp_dir("aff_hier");
  // Parent: scale 2, rotate 90 degrees about z, translate (1, 0, 0). Child: animated translation.
  const std::string path = aff(dir, "s.aff", R"(
v
from 0 0 10
at 0 0 0
up 0 1 0
angle 45
hither 0.1
resolution 64 64
l 0 10 10
a 0 2 3
xs 2 2 2  0 0 1 90  1 0 0
{
  p 3
  1 0 0
  0 1 0
  0 0 1
  x mover
  {
    p 3
    0 0 0
    1 0 0
    0 1 0
  }
}
k mover
{
  transl 4
  -1  0 0 0  0 0 0
   0  0 0 0  0 0 0
   2  0 0 3  0 0 0
   3  0 0 3  0 0 0
}
)");
  const Scene s = load_aff(path);
  ASSERT_EQ(s.triangle_count(), 2u);
  ASSERT_EQ(s.frame_count(), 3u);
  std::vector<Vec3> p;
  s.frames->positions(0, p);
  auto near = [](Vec3 a, Vec3 b) { return length(a - b) < 1e-5f; };
  // (1,0,0) -> scale (2,0,0) -> rotate (0,2,0) -> translate (1,2,0)
  EXPECT_TRUE(near(p[0], {1, 2, 0})) << p[0].x << " " << p[0].y << " " << p[0].z;
  EXPECT_TRUE(near(p[1], {-1, 0, 0}));
  EXPECT_TRUE(near(p[2], {1, 0, 2}));
  // Child at t = 0: the mover is at its key (0, 0, 0): parent only.
  EXPECT_TRUE(near(p[4], {1, 2, 0}));
  // Last frame, t = 2: mover translation (0, 0, 3), then the parent: z scaled by 2 -> +6.
  s.frames->positions(2, p);
  EXPECT_TRUE(near(p[3], {1, 0, 6}));
  EXPECT_TRUE(near(p[4], {1, 2, 6}));
  EXPECT_EQ(s.light.position, (Vec3{0, 10, 10}));
  EXPECT_EQ(s.camera.fov_y, 45.0f);
}

TEST(Aff, AnimatedCameraFollowsItsKeys) {
  const std::string dir = temp_dir("aff_cam");
  const std::string path = aff(dir, "c.aff", R"(
a 0 1 2
p 3
0 0 0
1 0 0
0 1 0
k camera
{
  transl 4
  -1  0 0 5  0 0 0
   0  0 0 5  0 0 0
   1  0 0 9  0 0 0
   2  0 0 9  0 0 0
  rot 4
  -1  0 1 0 0   0 0 0
   0  0 1 0 0   0 0 0
   1  0 1 0 90  0 0 0
   2  0 1 0 90  0 0 0
}
)");
  const Scene s = load_aff(path);
  ASSERT_EQ(s.frame_cameras.size(), 2u);
  EXPECT_NEAR(length(s.frame_cameras[0].eye - Vec3{0, 0, 5}), 0, 1e-5f);
  const Vec3 d0 = s.frame_cameras[0].look_at - s.frame_cameras[0].eye;
  EXPECT_NEAR(length(d0 - Vec3{0, 0, -1}), 0, 1e-5f) << "identity rotation looks down -z";
  EXPECT_NEAR(length(s.frame_cameras[1].eye - Vec3{0, 0, 9}), 0, 1e-5f);
  const Vec3 d1 = s.frame_cameras[1].look_at - s.frame_cameras[1].eye;
  EXPECT_NEAR(length(d1 - Vec3{-1, 0, 0}), 0, 1e-4f) << "90 degrees about +y turns -z into -x";
}

TEST(Aff, AnAnimatedCameraErrorNamesItsKeyframeBlockAndFrame) {
  const std::string dir = temp_dir("aff_cam_bad");
  const std::string path = aff(dir, "bad.aff", R"(
a 0 1 2
p 3
0 0 0
1 0 0
0 1 0
k camera
{
  transl 4
  -1  0 0 5  0 0 0
   0  0 0 5  0 0 0
   1  0 0 2e12  0 0 0
   2  0 0 2e12  0 0 0
}
)");
  expect_error([&] { (void)load_aff(path); },
               {path + ":7: the camera keyframes ('k camera') at frame 1", "the eye is not a finite point within 1e12"});
}

TEST(Aff, AWarningOfAPartIncludedManyTimesIsSaidOnceWithACount) {
  const std::string dir = temp_dir("aff_warn_once");
  aff(dir, "part.aff", "f 1 0 0 1 0 1 0.5 0\np 3 0 0 0 1 0 0 0 1 0\n");  // transparent, with an index of refraction of 0: clamped, with a warning
  const std::string path = aff(dir, "all.aff", "i 0 part.aff\ni 0 part.aff\ni 0 part.aff\nx nowhere\n{\ni 0 part.aff\n}\n");
  const Scene s = load_aff(path);
  std::size_t ior = 0;
  for (const std::string& w : s.warnings) {
    if (w.find("index of refraction") == std::string::npos) continue;
    ++ior;
    EXPECT_NE(w.find("(4 times)"), std::string::npos) << w;
  }
  EXPECT_EQ(ior, 1u) << "one line for the four copies";
  EXPECT_EQ(s.triangle_count(), 4u);
}

TEST(Aff, MeshWithTexturecoordsAndAMissingTextureWarns) {
  const std::string dir = temp_dir("aff_mesh");
  const std::string path = aff(dir, "m.aff", R"(
fm 0 0 0  0.5 0.5 0.5  0 0 0  1 0 1
m
vertices 4
0 0 0
1 0 0
1 1 0
0 1 0
normals 1
0 0 1
texturecoords 4 nowhere.ppm
0 0
1 0
1 1
0 1
triangles 2
0 1 2  0 0 0  0 1 2
0 2 3  0 0 0  0 2 3
)");
  const Scene s = load_aff(path);
  EXPECT_EQ(s.triangle_count(), 2u);
  ASSERT_FALSE(s.warnings.empty());
  EXPECT_NE(s.warnings[0].find("nowhere.ppm"), std::string::npos);
  EXPECT_EQ(s.materials[s.material_ids[0]].diffuse.x, 0.5f);
}

bool near3(Vec3 a, Vec3 b, float eps = 1e-5f) { return length(a - b) < eps; }
std::string str(Vec3 v) { return std::to_string(v.x) + " " + std::to_string(v.y) + " " + std::to_string(v.z); }

/// Each edge (by vertex index) used by exactly two triangles.
bool closed(const Scene& s) {
  std::map<std::pair<std::uint32_t, std::uint32_t>, int> uses;
  for (std::size_t t = 0; t < s.indices.size(); t += 3)
    for (std::size_t k = 0; k < 3; ++k) ++uses[std::minmax(s.indices[t + k], s.indices[t + (k + 1) % 3])];
  for (const auto& [e, n] : uses)
    if (n != 2) return false;
  return true;
}

void write_ppm(const std::string& path) {
  // 2 x 1 binary PPM: red, blue.
  const std::string bytes = std::string("P6\n2 1\n255\n") + std::string("\xff\x00\x00\x00\x00\xff", 6);
  write_text(path, bytes);
}

TEST(AffConstructs, TexturedTriangleTtCarriesItsTextureCoordinates) {
  const std::string dir = temp_dir("aff_tt");
  write_ppm(dir + "/t.ppm");
  const Scene s = load_aff(aff(dir, "tt.aff", "f 1 1 1 1 0 0 0 1\ntt t.ppm\n0 0 0  0.25 0.5\n2 0 0  1.5 0\n0 3 0  0 -1\n"));
  ASSERT_EQ(s.triangle_count(), 1u);
  const Material& m = s.materials[s.material_ids[0]];
  ASSERT_TRUE(m.diffuse_map) << "t.ppm is the triangle's texture";
  EXPECT_EQ(m.diffuse.x, 1.0f) << "on the current material";
  const Vec2 uv0 = s.texcoords[s.texcoord_indices[0]], uv1 = s.texcoords[s.texcoord_indices[1]], uv2 = s.texcoords[s.texcoord_indices[2]];
  EXPECT_EQ(uv0.x, 0.25f); EXPECT_EQ(uv0.y, 0.5f);
  EXPECT_EQ(uv1.x, 1.5f);  EXPECT_EQ(uv1.y, 0.0f);
  EXPECT_EQ(uv2.x, 0.0f);  EXPECT_EQ(uv2.y, -1.0f);
  std::vector<Vec3> p;
  s.frames->positions(0, p);
  EXPECT_EQ(p[s.indices[1]], (Vec3{2, 0, 0}));
  EXPECT_EQ(p[s.indices[2]], (Vec3{0, 3, 0}));
  EXPECT_TRUE(s.normal_indices.empty()) << "no patch: flat shading";
}

TEST(AffConstructs, TexturedPatchTtpHasUnitNormalsAndTexture) {
  const std::string dir = temp_dir("aff_ttp");
  write_ppm(dir + "/t.ppm");
  const Scene s = load_aff(aff(dir, "ttp.aff", "ttp t.ppm\n0 0 0  0 0 2  0 0\n1 0 0  0 3 0  1 0\n0 1 0  4 0 0  0 1\n"));
  ASSERT_EQ(s.triangle_count(), 1u);
  ASSERT_EQ(s.normal_indices.size(), 3u);
  const FrameData f(s, 0);
  const SceneView v = f.view();
  EXPECT_EQ(v.normals[v.normal_indices[0]], (Vec3{0, 0, 1})) << "normalised on load";
  EXPECT_EQ(v.normals[v.normal_indices[1]], (Vec3{0, 1, 0}));
  EXPECT_EQ(v.normals[v.normal_indices[2]], (Vec3{1, 0, 0}));
  EXPECT_EQ(s.texcoords[s.texcoord_indices[1]].x, 1.0f);
  EXPECT_EQ(s.texcoords[s.texcoord_indices[2]].y, 1.0f);
  EXPECT_TRUE(s.materials[s.material_ids[0]].diffuse_map);
}

TEST(AffConstructs, PatchNormalsFollowTheirTransformLikeFacetNormals) {
  // pp inside xs scale (2 1 1): normals go through the cofactor of the scale,
  // diag(1, 2, 2): (1, 0, 1) -> (1, 0, 2) / sqrt 5. Plain p has none.
  const std::string dir = temp_dir("aff_pp");
  const Scene s = load_aff(aff(dir, "pp.aff", R"(
p 3  0 0 5  1 0 5  0 1 5
xs 2 1 1  0 0 1 0  0 0 0
{
  pp 3
  0 0 0  1 0 1
  1 0 0  1 0 1
  0 1 0  0 0 1
}
)"));
  ASSERT_EQ(s.triangle_count(), 2u);
  ASSERT_EQ(s.normal_indices.size(), 6u);
  EXPECT_EQ(s.normal_indices[0], kInvalidId) << "the p polygon shades flat";
  const FrameData f(s, 0);
  const SceneView v = f.view();
  EXPECT_TRUE(near3(v.normals[v.normal_indices[3]], Vec3{1, 0, 2} / std::sqrt(5.0f))) << str(v.normals[v.normal_indices[3]]);
  EXPECT_TRUE(near3(v.normals[v.normal_indices[5]], Vec3{0, 0, 1}));
  EXPECT_EQ(f.view().positions[s.indices[4]], (Vec3{2, 0, 0}));
}

TEST(AffConstructs, AnimatedTriangleTpaMorphsLinearlyBetweenKeys) {
  // Keys at t = 0, 1, 3; frames at t = 0, 1, 2, 3, 4 (a 0 4 5); inside a
  // translation by (10, 0, 0). Hand-computed:
  //   t = 2 is half way from key 1 (z = 2) to key 2 (z = 4, x and y doubled);
  //   t = 4 is after the last key: clamped to it.
  const std::string dir = temp_dir("aff_tpa");
  const Scene s = load_aff(aff(dir, "tpa.aff", R"(
a 0 4 5
xs 1 1 1  0 0 1 0  10 0 0
{
  tpa 3
  0
  0 0 0  0 0 1
  1 0 0  0 0 1
  0 1 0  0 0 1
  1
  0 0 2  1 0 0
  1 0 2  1 0 0
  0 1 2  1 0 0
  3
  0 0 4  1 0 0
  2 0 4  1 0 0
  0 2 4  0 1 0
}
)"));
  ASSERT_EQ(s.triangle_count(), 1u);
  ASSERT_EQ(s.frame_count(), 5u);
  struct Expect { std::size_t frame; Vec3 p0, p1, p2, n0, n2; };
  const float h = std::sqrt(0.5f);
  const Expect cases[] = {
      {0, {10, 0, 0}, {11, 0, 0}, {10, 1, 0}, {0, 0, 1}, {0, 0, 1}},
      {1, {10, 0, 2}, {11, 0, 2}, {10, 1, 2}, {1, 0, 0}, {1, 0, 0}},
      {2, {10, 0, 3}, {11.5f, 0, 3}, {10, 1.5f, 3}, {1, 0, 0}, {h, h, 0}},
      {3, {10, 0, 4}, {12, 0, 4}, {10, 2, 4}, {1, 0, 0}, {0, 1, 0}},
      {4, {10, 0, 4}, {12, 0, 4}, {10, 2, 4}, {1, 0, 0}, {0, 1, 0}},
  };
  for (const Expect& e : cases) {
    const FrameData f(s, e.frame);
    const SceneView v = f.view();
    EXPECT_TRUE(near3(v.positions[s.indices[0]], e.p0)) << "frame " << e.frame << ": " << str(v.positions[s.indices[0]]);
    EXPECT_TRUE(near3(v.positions[s.indices[1]], e.p1)) << "frame " << e.frame << ": " << str(v.positions[s.indices[1]]);
    EXPECT_TRUE(near3(v.positions[s.indices[2]], e.p2)) << "frame " << e.frame << ": " << str(v.positions[s.indices[2]]);
    EXPECT_TRUE(near3(v.normals[v.normal_indices[0]], e.n0)) << "frame " << e.frame << ": " << str(v.normals[v.normal_indices[0]]);
    EXPECT_TRUE(near3(v.normals[v.normal_indices[2]], e.n2)) << "frame " << e.frame << ": " << str(v.normals[v.normal_indices[2]]);
  }
  // Between key 0 and key 1 (t = 0.5, a 0 1 3 makes frame 1 that time): z = 1,
  // the normal half way from +z to +x, renormalised.
  const Scene half = load_aff(aff(dir, "tpa2.aff", "a 0 1 3\ntpa 2\n0\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n1\n0 0 2 1 0 0\n1 0 2 1 0 0\n0 1 2 1 0 0\n"));
  const FrameData f(half, 1);
  EXPECT_TRUE(near3(f.view().positions[half.indices[1]], {1, 0, 1}));
  EXPECT_TRUE(near3(f.view().normals[f.view().normal_indices[1]], {h, 0, h}));
  // Keys 6e38 apart: the lerp is done in double (b - a overflows float). Half way: x = 1.
  const Scene wide = load_aff(aff(dir, "tpaw.aff", "a 0 1 3\ntpa 2\n0\n-3e38 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n1\n3e38 2 0 0 0 1\n3 0 0 0 0 1\n2 1 0 0 0 1\n"));
  const FrameData fw(wide, 1);
  const std::vector<Vec3> pw(fw.view().positions.begin(), fw.view().positions.end());
  EXPECT_TRUE(near3(pw[wide.indices[1]], {2, 0, 0})) << str(pw[wide.indices[1]]);
  EXPECT_TRUE(near3(pw[wide.indices[2]], {1, 1, 0})) << str(pw[wide.indices[2]]);
  // One key: a static triangle.
  const Scene one = load_aff(aff(dir, "tpa1.aff", "a 0 1 2\ntpa 1\n5\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n"));
  EXPECT_TRUE(near3(FrameData(one, 1).view().positions[one.indices[1]], {1, 0, 0}));
}

TEST(AffConstructs, SphereIsAClosedUvSphereWithExactNormals) {
  const std::string dir = temp_dir("aff_s");
  const std::string path = aff(dir, "s.aff", "s 1 2 3 0.5\ns -4 0 0 -2\n");
  AffOptions o;
  o.tessellation = 8;  // 8 segments, 4 rings: 2 + 8 * 3 vertices, 2 * 8 * 3 triangles each
  const Scene s = load_aff(path, o);
  ASSERT_EQ(s.triangle_count(), 2u * 48u);
  EXPECT_EQ(s.vertex_count, 2u * 26u);
  EXPECT_TRUE(closed(s)) << "each sphere is closed";
  const FrameData f(s, 0);
  const SceneView v = f.view();
  for (std::size_t t = 0; t < s.triangle_count(); ++t)
    for (std::size_t k = 0; k < 3; ++k) {
      const std::uint32_t vi = s.indices[3 * t + k], ni = s.normal_indices[3 * t + k];
      const bool first = t < 48;
      const Vec3 c = first ? Vec3{1, 2, 3} : Vec3{-4, 0, 0};
      const float r = first ? 0.5f : 2.0f;
      ASSERT_NEAR(length(v.positions[vi] - c), r, 1e-5f);
      // Outward for r > 0; inward for a negative radius (only the inside visible).
      ASSERT_TRUE(near3(v.normals[ni], (v.positions[vi] - c) / (first ? r : -r), 1e-4f)) << t;
    }
  EXPECT_EQ(load_aff(path).triangle_count(), 2u * 2u * 16u * 7u) << "the default tessellation is 16";
  LoadOptions lo;
  lo.tessellation = 4;
  EXPECT_EQ(load_scene_path(path, lo).triangle_count(), 2u * 2u * 4u * 1u) << "--tessellation reaches the loader";
}

TEST(AffConstructs, ConeAndCylinderHaveTheirSideNormals) {
  const std::string dir = temp_dir("aff_c");
  AffOptions o;
  o.tessellation = 6;
  // Truncated cone along +y: base radius 1 at y = 0, apex radius 0.5 at y = 2.
  // Its side normal: radial * h + axis * (rb - ra) = 2 radial + 0.5 y, normalised.
  const Scene s = load_aff(aff(dir, "c.aff", "c\n0 0 0 1\n0 2 0 0.5\n"), o);
  ASSERT_EQ(s.triangle_count(), 12u);
  const FrameData f(s, 0);
  const SceneView v = f.view();
  const float ny = 0.5f / std::sqrt(4.25f), nr = 2.0f / std::sqrt(4.25f);
  for (std::size_t i = 0; i < s.indices.size(); ++i) {
    const Vec3 p = v.positions[s.indices[i]], n = v.normals[s.normal_indices[i]];
    const bool base = std::fabs(p.y) < 1e-6f;
    ASSERT_TRUE(base || std::fabs(p.y - 2) < 1e-6f);
    ASSERT_NEAR(std::hypot(p.x, p.z), base ? 1.0f : 0.5f, 1e-5f);
    const Vec3 radial = normalize(Vec3{p.x, 0, p.z});
    ASSERT_TRUE(near3(n, radial * nr + Vec3{0, ny, 0}, 1e-4f)) << str(n);
  }
  // A true cone (apex radius 0): one triangle per segment; a cylinder with
  // both radii negative: the inside is visible, normals point to the axis.
  EXPECT_EQ(load_aff(aff(dir, "cone.aff", "c 0 0 0 1  0 1 0 0\n"), o).triangle_count(), 6u);
  const Scene cyl = load_aff(aff(dir, "cyl.aff", "c 0 0 0 -1  0 0 3 -1\n"), o);
  ASSERT_EQ(cyl.triangle_count(), 12u);
  const FrameData fc(cyl, 0);
  for (std::size_t i = 0; i < cyl.indices.size(); ++i) {
    const Vec3 p = fc.view().positions[cyl.indices[i]];
    ASSERT_TRUE(near3(fc.view().normals[cyl.normal_indices[i]], -normalize(Vec3{p.x, p.y, 0}), 1e-4f));
  }
}

TEST(AffConstructs, MeshNormalsAreUsedPerCorner) {
  const std::string dir = temp_dir("aff_mn");
  const Scene s = load_aff(aff(dir, "m.aff", R"(
m
vertices 3
0 0 0
1 0 0
0 1 0
normals 2
0 0 1
0 1 0
triangles 1
0 1 2  1 0 1
)"));
  const FrameData f(s, 0);
  EXPECT_EQ(f.view().normals[f.view().normal_indices[0]], (Vec3{0, 1, 0}));
  EXPECT_EQ(f.view().normals[f.view().normal_indices[1]], (Vec3{0, 0, 1}));
}

TEST(BadAff, IncludesAndBlocksNestedTooDeeplyAreErrorsNotStackOverflows) {
  const std::string dir = temp_dir("aff_deep");
  const std::string tri = "p 3\n0 0 0\n1 0 0\n0 1 0\n";
  // A chain of 40 files, each including the next: no cycle, but deeper than 32.
  for (int i = 0; i < 40; ++i)
    aff(dir, "level" + std::to_string(i) + ".aff", tri + (i + 1 < 40 ? "i 0 level" + std::to_string(i + 1) + ".aff\n" : ""));
  expect_error([&] { load_aff(dir + "/level0.aff"); }, {"level31.aff:5:", "includes nested deeper than 32"});
  // 32 files deep load: level 31 made a leaf.
  aff(dir, "level31.aff", tri);
  EXPECT_EQ(load_aff(dir + "/level0.aff").triangle_count(), 32u);
  // 300 nested transform blocks.
  std::string deep;
  for (int i = 0; i < 300; ++i) deep += "xs 1 1 1 0 0 1 0 0 0 0\n{\n";
  deep += tri;
  for (int i = 0; i < 300; ++i) deep += "}\n";
  expect_error([&] { load_aff(aff(dir, "blocks.aff", deep)); }, {"blocks.aff:514:", "blocks nested deeper than 256"});
}

TEST(BadAff, NamesLongerThanTheFileSystemAllowsAreMissingFilesNotCrashes) {
  // Found by the CI fuzz smoke run: std::filesystem::exists threw
  // filesystem_error (ENAMETOOLONG) on a 300-character texture name.
  const std::string dir = temp_dir("aff_long");
  const std::string name(300, 'x');
  const Scene s = load_aff(aff(dir, "tex.aff", "m\nvertices 3\n0 0 0\n1 0 0\n0 1 0\ntexturecoords 3 " + name +
                                                   ".ppm\n0 0\n1 0\n0 1\ntriangles 1\n0 1 2 0 1 2\n"));
  EXPECT_EQ(s.triangle_count(), 1u);
  ASSERT_FALSE(s.warnings.empty());
  EXPECT_NE(s.warnings[0].find("not found next to the scene"), std::string::npos) << s.warnings[0];
  expect_error([&] { load_aff(aff(dir, "inc.aff", "p 3\n0 0 0\n1 0 0\n0 1 0\ni 0 " + name + ".aff\n")); },
               {"inc.aff:5:", "does not exist"});
  expect_error([&] { load_aff(dir + "/" + name + ".aff"); }, {"no such file"});
}

TEST(BadAff, EveryMalformedConstructNamesFileAndLine) {
  const std::string dir = temp_dir("aff_bad");
  const std::string tri = "p 3\n0 0 0\n1 0 0\n0 1 0\n";
  expect_error([&] { load_aff(aff(dir, "trunc.aff", "m\nvertices 3\n0 0 0\n1 0")); }, {"trunc.aff:2:", "larger than the rest of the file"});
  expect_error([&] { load_aff(aff(dir, "trunc2.aff", tri + "xs 1 1 1\n0 0")); }, {"trunc2.aff:6:", "unexpected end of file: expected a rotation axis"});
  expect_error([&] { load_aff(aff(dir, "unknown.aff", tri + "teapot 1 2 3\n")); }, {"unknown.aff:5:", "unknown keyword 'teapot'"});
  expect_error([&] { load_aff(aff(dir, "missing.aff", tri + "i 0 nothere.aff\n")); }, {"missing.aff:5:", "nothere.aff", "does not exist"});
  expect_error([&] { load_aff(aff(dir, "self.aff", tri + "i 0 self.aff\n")); }, {"self.aff:5:", "include cycle"});
  aff(dir, "a.aff", tri + "i 0 b.aff\n");
  aff(dir, "b.aff", tri + "i 0 a.aff\n");
  expect_error([&] { load_aff(dir + "/a.aff"); }, {"b.aff:5:", "include cycle"});
  expect_error([&] { load_aff(aff(dir, "extra.aff", tri + "}\n")); }, {"extra.aff:5:", "'}' without a matching '{'"});
  expect_error([&] { load_aff(aff(dir, "open.aff", "xs 1 1 1 0 0 1 0 0 0 0\n{\n" + tri)); }, {"open.aff", "missing '}' for the block opened at line 2"});
  expect_error([&] { load_aff(aff(dir, "onekey.aff", tri + "a 0 1 2\nk m\n{\ntransl 1\n0 1 2 3 0 0 0\n}\n")); },
               {"onekey.aff:8", "at least 4 keys", "got 1"});
  expect_error([&] { load_aff(aff(dir, "badnum.aff", "p 3\n0 0 0\n1 x 0\n0 1 0\n")); }, {"badnum.aff:3:", "expected a polygon vertex, got 'x'"});
  expect_error([&] { load_aff(aff(dir, "index.aff", "m\nvertices 3\n0 0 0\n1 0 0\n0 1 0\ntriangles 1\n0 1 7\n")); },
               {"index.aff:7:", "vertex index 7 is out of range"});
  expect_error([&] { load_aff(aff(dir, "huge.aff", "m\nvertices 99999999\n0 0 0\n")); }, {"huge.aff:2:", "larger than the rest of the file"});
  expect_error([&] { load_aff(aff(dir, "empty.aff", "# nothing\n")); }, {"empty.aff", "no triangles"});
  expect_error([&] { load_aff(aff(dir, "tpa.aff", "tpa 1\n0\n0 0 0 0 0 1\n")); }, {"tpa.aff:1:", "larger than the rest of the file could hold"});
  expect_error([&] { load_aff(aff(dir, "tpa0.aff", "tpa 0\n0 0 0\n")); }, {"tpa0.aff:1:", "at least 1 key"});
  expect_error([&] { load_aff(aff(dir, "tt.aff", "tt tex.ppm\n0 0 0 0 0\n1 0 0 1 0\n")); }, {"tt.aff:4:", "unexpected end of file: expected a triangle vertex"});
  expect_error([&] { load_aff(aff(dir, "s0.aff", "s 0 0 0 0\n")); }, {"s0.aff:1:", "radius must not be 0"});
  expect_error([&] { load_aff(aff(dir, "cmix.aff", "c 0 0 0 -1 0 1 0 1\n")); }, {"cmix.aff:1:", "same sign"});
  expect_error([&] { load_aff(aff(dir, "tp.aff", "tp 1\n")); }, {"tp.aff:1:", "unknown keyword 'tp'"});
  expect_error([&] { load_aff(aff(dir, "big.aff", "p 3 1e39 0 0 1 0 0 0 1 0\n")); }, {"big.aff:1:", "'1e39' is beyond the single-precision range"});
  expect_error([&] { load_aff(aff(dir, "inf.aff", "p 3 inf 0 0 1 0 0 0 1 0\n")); }, {"inf.aff:1:", "'inf' is not finite"});
  expect_error([&] { load_aff(aff(dir, "cam.aff", "p 3 0 0 0 1 0 0 0 1 0\nv\nfrom 1 1 1\nat 1 1 1\n")); },
               {"cam.aff:2:", "camera: the eye and the look-at point coincide"});
  // Found by a hostile review: a long axis is not "coincident", huge tessellated
  // surfaces are named with their line.
  expect_error([&] { load_aff(aff(dir, "clong.aff", "c 0 0 0 1 0 1e30 0 1\n")); }, {"clong.aff:1:", "beyond +-1e10"});
  // A base and apex closer than float's smallest normal number: no axis (it was called "beyond +-1e18").
  expect_error([&] { load_aff(aff(dir, "cflat.aff", "c 0 0 0 1  0 1e-40 0 1\n")); },
               {"cflat.aff:1:", "the cone's base and apex nearly coincide (1e-40 apart)"});
  expect_error([&] { load_aff(aff(dir, "cinf.aff", "c -3e38 0 0 1 3e38 0 0 1\n")); }, {"cinf.aff:1:", "longer than single precision"});
  expect_error([&] { load_aff(aff(dir, "shuge.aff", "p 3 0 0 0 1 0 0 0 1 0\ns 0 0 0 1e30\n")); }, {"shuge.aff:2:", "beyond +-1e10"});
  expect_error([] { load_aff("/nonexistent/scene.aff"); }, {"/nonexistent/scene.aff", "no such file"});
}

TEST(BadTexture, AnInvalidImageInAnAffIsAWarning) {
  const std::string dir = temp_dir("aff_badtex");
  write_text(dir + "/broken.ppm", "P6\n4 4\n255\nshort");
  const std::string path = aff(dir, "t.aff", "m\nvertices 3\n0 0 0\n1 0 0\n0 1 0\ntexturecoords 3 broken.ppm\n0 0\n1 0\n0 1\ntriangles 1\n0 1 2 0 1 2\n");
  const Scene s = load_aff(path);
  ASSERT_FALSE(s.warnings.empty());
  EXPECT_NE(s.warnings[0].find("broken.ppm"), std::string::npos);
  EXPECT_NE(s.warnings[0].find("truncated PNM"), std::string::npos);
}

}  // namespace
}  // namespace atracer::test
