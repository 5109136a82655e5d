// Smooth shading (issue 15): vertex normals from OBJ `vn`, PLY `nx ny nz` and
// AFF patches reach the frame, are interpolated at the hit, and change the
// image; scenes without normals stay flat unless they ask for smoothing, and
// then get normals recomputed from every frame's positions.
#include <gtest/gtest.h>

#include <cmath>

#include "atracer/accel/accel.h"
#include "atracer/render/integrators.h"
#include "atracer/render/renderer.h"
#include "atracer/scene/aff_loader.h"
#include "atracer/scene/catalog.h"
#include "atracer/scene/obj_loader.h"
#include "atracer/scene/ply_loader.h"
#include "atracer/scene/procedural.h"
#include "test_util.h"

namespace atracer::test {
namespace {

bool near3(Vec3 a, Vec3 b, float eps = 1e-5f) { return length(a - b) < eps; }

TEST(Normals, ObjVertexNormalsArePerCornerAndNormalised) {
  const std::string dir = temp_dir("normals_obj");
  write_text(dir + "/a.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvn 0 0 2\nvn 0 3 0\nf 1//1 2//2 3//1\nf 2 4 3\n");
  const Scene s = load_obj_sequence({dir + "/a.obj"});
  ASSERT_EQ(s.normal_indices.size(), 6u);
  EXPECT_EQ(s.normal_indices[3], kInvalidId) << "the face without vn shades flat";
  const FrameData f(s, 0);
  const SceneView v = f.view();
  EXPECT_EQ(v.normals[v.normal_indices[0]], (Vec3{0, 0, 1}));
  EXPECT_EQ(v.normals[v.normal_indices[1]], (Vec3{0, 1, 0}));
  // Interpolated at u = v = 0.25: (0.5 (0,0,1) + 0.25 (0,1,0) + 0.25 (0,0,1)) normalised.
  const Hit h{1.0f, 0, 0.25f, 0.25f};
  EXPECT_TRUE(near3(shading_normal(v, h, {0, 0, 1}), normalize(Vec3{0, 0.25f, 0.75f})));
  // Facing: a geometric normal on the other side turns the shading normal over.
  EXPECT_TRUE(near3(shading_normal(v, h, {0, 0, -1}), -normalize(Vec3{0, 0.25f, 0.75f})));
  const Hit flat{1.0f, 1, 0.25f, 0.25f};
  EXPECT_EQ(shading_normal(v, flat, {0, 0, 1}), (Vec3{0, 0, 1}));
}

TEST(Normals, ObjSequenceNormalsChangeWithTheFrame) {
  const std::string dir = temp_dir("normals_seq");
  write_text(dir + "/f_0.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n");
  write_text(dir + "/f_1.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 1 0 0\nf 1//1 2//1 3//1\n");
  write_text(dir + "/g_1.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
  const Scene s = load_obj_sequence({dir + "/f_0.obj", dir + "/f_1.obj"});
  EXPECT_EQ(FrameData(s, 0).view().normals[0], (Vec3{0, 0, 1}));
  EXPECT_EQ(FrameData(s, 1).view().normals[0], (Vec3{1, 0, 0}));
  // A frame without the normals is a topology of its own (it shades flat).
  const Scene g = load_obj_sequence({dir + "/f_0.obj", dir + "/g_1.obj"});
  ASSERT_EQ(g.topologies.size(), 2u);
  EXPECT_EQ(FrameData(g, 0).view().normals[0], (Vec3{0, 0, 1}));
  EXPECT_TRUE(FrameData(g, 1).view().normal_indices.empty()) << "frame 1 has no vn";
}

TEST(Normals, PlyNxNyNzAreVertexNormals) {
  const std::string dir = temp_dir("normals_ply");
  write_text(dir + "/n.ply",
             "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
             "property float nx\nproperty float ny\nproperty float nz\nelement face 1\nproperty list uchar int vertex_indices\n"
             "end_header\n0 0 0 0 0 5\n1 0 0 0 5 0\n0 1 0 nan 0 0\n3 0 1 2\n");
  const Scene s = load_ply(dir + "/n.ply");
  ASSERT_EQ(s.normal_indices, s.indices);
  const FrameData f(s, 0);
  EXPECT_EQ(f.view().normals[0], (Vec3{0, 0, 1}));
  EXPECT_EQ(f.view().normals[1], (Vec3{0, 1, 0}));
  EXPECT_EQ(f.view().normals[2], (Vec3{0, 0, 0})) << "a NaN normal becomes 0: the facet normal is used there";
  EXPECT_EQ(shading_normal(f.view(), Hit{1, 0, 0, 1}, {0, 0, 1}), (Vec3{0, 0, 1})) << "at that vertex";
}

TEST(Normals, SmoothScenesRecomputeNormalsFromEveryFrame) {
  // A roof of two triangles meeting at the ridge x = 0, y = 1 at right angles.
  // Hand-computed facet normals (p1 - p0) x (p2 - p0): left (1, -1, 0), right
  // (-1, -1, 0); the ridge vertices get their sum, normalised: (0, -1, 0).
  Scene flat;
  flat.name = "roof";
  flat.vertex_count = 4;
  flat.indices = {0, 1, 2, 1, 3, 2};
  flat.material_ids = {0, 0};
  flat.materials.emplace_back();
  flat.frames = std::make_shared<StoredFrames>(std::vector<std::vector<Vec3>>{
      {{-1, 0, 0}, {0, 1, 0}, {0, 1, 1}, {1, 0, 0}}, {{-2, 0, 0}, {0, 1, 0}, {0, 1, 1}, {1, 0, 0}}});
  flat.validate();
  EXPECT_FALSE(FrameData(flat, 0).has_normals());
  Scene smooth = flat;
  smooth.smooth = true;
  const FrameData f0(smooth, 0);
  ASSERT_TRUE(f0.has_normals());
  EXPECT_TRUE(near3(f0.view().normals[1], {0, -1, 0}));
  EXPECT_TRUE(near3(f0.view().normals[0], normalize(Vec3{1, -1, 0})));
  EXPECT_TRUE(near3(f0.view().normals[3], normalize(Vec3{-1, -1, 0})));
  // Frame 1 moves vertex 0 to x = -2: the left facet is now (2, 1, 0) x (2, 1, 1)
  // = (1, -2, 0), from frame 1's positions; the ridge sums it with the right
  // facet, area-weighted: (1, -2, 0) + (-1, -1, 0) = (0, -3, 0).
  const FrameData f1(smooth, 1);
  EXPECT_TRUE(near3(f1.view().normals[0], normalize(Vec3{1, -2, 0})));
  EXPECT_TRUE(near3(f1.view().normals[1], {0, -1, 0}));
  // A scene that has normals ignores smooth (its own normals are used).
  Scene given = smooth;
  given.normal_indices = {0, 0, 0, 0, 0, 0};
  given.frames = std::make_shared<StoredFrames>(std::vector<std::vector<Vec3>>{{{-1, 0, 0}, {0, 1, 0}, {0, 1, 1}, {1, 0, 0}}},
                                                std::vector<std::vector<Vec3>>{{{0, 0, 7}}});
  EXPECT_EQ(FrameData(given, 0).view().normals[0], (Vec3{0, 0, 1}));
}

TEST(Normals, CatalogSmoothKeyAndAnimationsRecompute) {
  const Catalog c = Catalog::parse(R"({"scenes": {"m": {"generator": "marbles", "params": {"marbles": 2, "frames": 2}, "smooth": true},
                                                  "r": {"generator": "random", "smooth": false}}})", "test");
  EXPECT_TRUE(c.load("m", ".").smooth);
  EXPECT_FALSE(c.load("r", ".").smooth);
  LoadOptions cli;
  cli.smooth = true;
  EXPECT_TRUE(c.load("r", ".", cli).smooth) << "--smooth wins";
  const std::string odir = temp_dir("normals_flat");
  write_text(odir + "/a.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n");
  LoadOptions flat;
  flat.smooth = false;
  EXPECT_FALSE(load_scene_path(odir + "/a.obj").normal_indices.empty());
  EXPECT_TRUE(load_scene_path(odir + "/a.obj", flat).normal_indices.empty()) << "--flat drops the file's normals";
  expect_error([] { Catalog::parse(R"({"scenes": {"x": {"generator": "random", "smooth": 1}}})", "cat.json"); },
               {"cat.json: scenes.x.smooth: expected true or false"});
  expect_error([] { Catalog::parse(R"({"scenes": {"x": {"generator": "random", "tessellation": 2}}})", "cat.json"); },
               {"scenes.x.tessellation", "[3, 4096]"});
  // A procedural animation of a scene with file normals shades with recomputed ones.
  const std::string dir = temp_dir("normals_anim");
  write_text(dir + "/a.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n");
  const Scene base = load_obj_sequence({dir + "/a.obj"});
  const Scene moved = make_animation(base, "deform", 3, 1);
  EXPECT_TRUE(moved.normal_indices.empty());
  EXPECT_TRUE(moved.smooth);
  EXPECT_TRUE(FrameData(moved, 2).has_normals());
}

/// Frame 0 of `s` rendered with a BVH from the scene's camera.
RenderResult render_frame0(const Scene& s, const std::string& mode, unsigned side, unsigned spp = 1) {
  const FrameData f(s, 0);
  auto accel = make_accel("bvh");
  build_structure(*accel, f.view(), {});
  const RenderContext ctx(*accel, s, f.view(), s.camera);
  RenderSettings rs;
  rs.width = rs.height = side;
  rs.spp = spp;
  return render(ctx, *make_integrator(mode), rs);
}

/// Sum of squared differences between horizontally neighbouring pixels: the
/// steps between flat facets make it large, smooth gradients small.
double variation(const Image& im) {
  double v = 0;
  for (std::size_t y = 0; y < im.height; ++y)
    for (std::size_t x = 1; x < im.width; ++x)
      for (std::size_t c = 0; c < 3; ++c) {
        const std::size_t i = (y * im.width + x) * 3 + c;
        const double d = static_cast<double>(im.rgb[i]) - static_cast<double>(im.rgb[i - 3]);
        v += d * d;
      }
  return v;
}

TEST(Normals, SmoothShadingChangesTheImageOfATessellatedSphere) {
  const std::string dir = temp_dir("normals_render");
  write_text(dir + "/s.aff", "v from 0 0 4 at 0 0 0 up 0 1 0 angle 40 hither 0.1 resolution 64 64\nl 3 3 5\ns 0 0 0 1\n");
  AffOptions o;
  o.tessellation = 10;
  Scene smooth = load_aff(dir + "/s.aff", o);
  Scene flat = smooth;
  flat.normal_indices.clear();
  ASSERT_FALSE(smooth.normal_indices.empty());
  auto render_image = [](const Scene& s, const std::string& mode) { return render_frame0(s, mode, 96).image; };
  for (const std::string mode : {"raycast", "whitted", "path"}) {
    const Image a = render_image(smooth, mode), b = render_image(flat, mode);
    EXPECT_NE(a.rgb, b.rgb) << mode << ": vertex normals change the shading";
    EXPECT_LT(variation(a), 0.8 * variation(b)) << mode << ": and make the facets' steps smaller";
  }
  // Recomputed normals of the closed tessellated sphere give the same smoothness.
  Scene recomputed = flat;
  recomputed.smooth = true;
  EXPECT_LT(variation(render_image(recomputed, "raycast")), 0.8 * variation(render_image(flat, "raycast")));
}

TEST(Normals, PathTracingAMaterialBrighterThanOneStaysFinite) {
  // Found by a hostile review: an AFF `f` with Kd 1e20 made the path tracer's
  // throughput overflow to inf and then NaN (black pixels, NaN in the EXR).
  const std::string dir = temp_dir("normals_nan");
  write_text(dir + "/n.aff", "v from 0 0 5 at 0 0 0 up 0 1 0 angle 45 hither 0.1 resolution 32 32\nl 2 2 5\n"
                             "f 1e20 1e20 1e20 0.5 0.5 10 0 1\ns 0 0 0 1\np 4 -3 -3 -2 3 -3 -2 3 3 -2 -3 3 -2\n");
  const RenderResult r = render_frame0(load_aff(dir + "/n.aff"), "path", 32, 4);
  for (const Vec3& c : r.linear) ASSERT_TRUE(is_finite(c));
}

TEST(Normals, RealScenesWithNormals) {
  ATRACER_REQUIRE_SHARED_SCENES();
  const Scene horse = load_ply(shared_scenes() + "/horse-cyberware/horse.ply");
  EXPECT_EQ(horse.normal_indices.size(), horse.indices.size()) << "horse.ply has nx ny nz";
  const Scene doll = load_scene_path(shared_scenes() + "/wooddoll/wooddoll_%02d.obj");
  ASSERT_FALSE(doll.normal_indices.empty()) << "the wooddoll frames have vn";
  const FrameData f0(doll, 0), f5(doll, 5);
  EXPECT_NE(std::vector<Vec3>(f0.view().normals.begin(), f0.view().normals.end()),
            std::vector<Vec3>(f5.view().normals.begin(), f5.view().normals.end()))
      << "their normals move with the frames";
  const Scene bunny = load_scene_path(shared_scenes() + "/stanford-bunny/stanford-bunny.obj");
  EXPECT_TRUE(bunny.normal_indices.empty()) << "no vn: flat unless --smooth";
}

}  // namespace
}  // namespace atracer::test
