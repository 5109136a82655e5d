// glTF 2.0 deformation (issue 45): a two-bone skinned cylinder and a
// morph-target quad, generated here, match their closed-form positions and
// normals at sampled frames; the skinned node's own transform is ignored;
// unsigned-byte weights are decoded and normalised; cubic-spline weights
// match a hand computation; every structure traces them as brute force;
// --animation picks an animation, --camera a camera, and a point light is
// read; bad skins are errors naming the JSON path.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "atracer/accel/two_level/instanced_accel.h"
#include "atracer/scene/catalog.h"
#include "atracer/scene/gltf_loader.h"
#include "atracer/scene/instanced_frame.h"
#include "atracer/scene/instancing.h"
#include "atracer/scene/gltf_deform.h"
#include "atracer/util/parallel.h"
#include "gltf_writer.h"
#include "test_util.h"
#include "two_level_util.h"

namespace atracer::test {
namespace {

using nlohmann::json;
constexpr float kPi = std::numbers::pi_v<float>;

constexpr int kRings = 5, kSides = 8;  // rings at y = 0, 0.5, 1, 1.5, 2

/// A cylinder of radius 0.5 along y from 0 to 2 (normals radial), skinned to
/// joint 0 (node 1, at the origin) below y = 1 and joint 1 (node 2, at y = 1
/// under node 1) above, half and half at y = 1 (u8 weights 128 and 128).
/// Over 1 s node 1 moves by (1, 0, 0) and node 2 turns 90 degrees about z.
/// The mesh's node 0 stands at (100, 0, 0), which skinning ignores.
GltfFile skinned_cylinder() {
  GltfFile g;
  std::vector<float> pos, nrm;
  std::vector<std::uint8_t> joints, weights;
  for (int r = 0; r < kRings; ++r)
    for (int s = 0; s < kSides; ++s) {
      const float a = 2 * kPi * static_cast<float>(s) / kSides, y = 0.5f * static_cast<float>(r);
      pos.insert(pos.end(), {0.5f * std::cos(a), y, 0.5f * std::sin(a)});
      nrm.insert(nrm.end(), {std::cos(a), 0, std::sin(a)});
      joints.insert(joints.end(), {0, 1, 0, 0});
      if (r < 2) weights.insert(weights.end(), {255, 0, 0, 0});
      else if (r == 2) weights.insert(weights.end(), {128, 128, 0, 0});
      else weights.insert(weights.end(), {0, 255, 0, 0});
    }
  std::vector<std::uint16_t> idx;
  for (int r = 0; r + 1 < kRings; ++r)
    for (int s = 0; s < kSides; ++s) {
      const auto a = static_cast<std::uint16_t>(r * kSides + s), b = static_cast<std::uint16_t>(r * kSides + (s + 1) % kSides);
      const auto c = static_cast<std::uint16_t>(a + kSides), d = static_cast<std::uint16_t>(b + kSides);
      idx.insert(idx.end(), {a, c, b, b, c, d});
    }
  const int p = g.floats(pos, "VEC3", 3), n = g.floats(nrm, "VEC3", 3);
  const int j = g.accessor(g.view(joints.data(), joints.size()), 5121, joints.size() / 4, "VEC4");
  const int w = g.accessor(g.view(weights.data(), weights.size()), 5121, weights.size() / 4, "VEC4");
  g.doc["accessors"][static_cast<std::size_t>(w)]["normalized"] = true;
  const int ix = g.accessor(g.view(idx.data(), idx.size() * 2), 5123, idx.size(), "SCALAR");
  // Inverse bind matrices (column-major): joint 0 at the origin, joint 1 at (0, 1, 0).
  const int ibm = g.floats({1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, -1, 0, 1}, "MAT4", 16);
  g.doc["meshes"] = json::array({{{"primitives", {{{"attributes", {{"POSITION", p}, {"NORMAL", n}, {"JOINTS_0", j}, {"WEIGHTS_0", w}}}, {"indices", ix}}}}}});
  g.doc["skins"] = json::array({{{"joints", {1, 2}}, {"inverseBindMatrices", ibm}}});
  g.doc["nodes"] = json::array({{{"mesh", 0}, {"skin", 0}, {"translation", {100, 0, 0}}}, {{"children", {2}}}, {{"translation", {0, 1, 0}}}});
  g.doc["scenes"] = json::array({{{"nodes", {0, 1}}}});
  const int times = g.floats({0.0f, 1.0f}, "SCALAR", 1);
  const int move = g.floats({0, 0, 0, 1, 0, 0}, "VEC3", 3);
  const float h = std::sqrt(0.5f);
  const int turn = g.floats({0, 0, 0, 1, 0, 0, h, h}, "VEC4", 4);
  g.doc["animations"] = json::array({{{"name", "bend"},
                                      {"samplers", {{{"input", times}, {"output", move}}, {{"input", times}, {"output", turn}}}},
                                      {"channels", {{{"sampler", 0}, {"target", {{"node", 1}, {"path", "translation"}}}},
                                                    {{"sampler", 1}, {"target", {{"node", 2}, {"path", "rotation"}}}}}}}});
  return g;
}

Vec3 rot_z(Vec3 v, float a) { return {std::cos(a) * v.x - std::sin(a) * v.y, std::sin(a) * v.x + std::cos(a) * v.y, v.z}; }

void expect_near(Vec3 a, Vec3 b, float tol, const std::string& what) {
  EXPECT_NEAR(a.x, b.x, tol) << what;
  EXPECT_NEAR(a.y, b.y, tol) << what;
  EXPECT_NEAR(a.z, b.z, tol) << what;
}

TEST(GltfDeform, ASkinnedCylinderBendsAsInClosedForm) {
  const Scene scene = load_gltf(skinned_cylinder().write(temp_dir("gltf_skin"), "c"));
  ASSERT_EQ(scene.frame_count(), 31u);
  const Instancing& inst = *scene.instancing;
  ASSERT_EQ(inst.meshes.size(), 1u);
  ASSERT_EQ(inst.meshes[0].frame_count(), 31u) << "it deforms";
  std::vector<Affine> transforms;
  std::vector<Vec3> p, n;
  for (const std::size_t f : {0u, 7u, 15u, 30u}) {
    const float t = static_cast<float>(f) / 30, theta = t * kPi / 2;
    inst.transforms(f, transforms);
    EXPECT_EQ(transforms[0].point({3, 4, 5}), (Vec3{3, 4, 5})) << "the skinned node's own transform is ignored";
    inst.meshes[0].frames->positions(f, p);
    inst.meshes[0].frames->normals(f, n);
    ASSERT_EQ(p.size(), static_cast<std::size_t>(kRings * kSides));
    ASSERT_EQ(n.size(), p.size());
    const Vec3 move{t, 0, 0}, knee{0, 1, 0};
    for (int r = 0; r < kRings; ++r)
      for (int s = 0; s < kSides; ++s) {
        const float a = 2 * kPi * static_cast<float>(s) / kSides;
        const Vec3 v{0.5f * std::cos(a), 0.5f * static_cast<float>(r), 0.5f * std::sin(a)}, nv{std::cos(a), 0, std::sin(a)};
        const Vec3 low = v + move, high = move + knee + rot_z(v - knee, theta);
        Vec3 want = r < 2 ? low : r > 2 ? high : (low + high) * 0.5f;
        // The blended normal: (I + R) / 2 is cos(theta / 2) times a turn by theta / 2 in xy, so its inverse transpose turns the same way.
        Vec3 want_n = r < 2 ? nv : r > 2 ? rot_z(nv, theta) : rot_z(Vec3{nv.x / std::cos(theta / 2), 0, nv.z}, theta / 2);
        want_n = normalize(want_n);
        const std::size_t i = static_cast<std::size_t>(r) * kSides + static_cast<std::size_t>(s);
        const std::string what = "frame " + std::to_string(f) + " vertex " + std::to_string(i);
        expect_near(p[i], want, 2e-6f, what);
        expect_near(n[i], want_n, 2e-6f, what + " normal");
      }
  }
  // The glb loads the same.
  const Scene glb = load_gltf(skinned_cylinder().write_glb(temp_dir("gltf_skin"), "c"));
  std::vector<Vec3> q;
  glb.instancing->meshes[0].frames->positions(15, q);
  scene.instancing->meshes[0].frames->positions(15, p);
  EXPECT_EQ(p, q);
}

/// A unit quad of two morph targets: target 0 lifts vertex 2 by (0, 0, 1),
/// target 1 vertex 3 by (0, 0, 2) and tilts its normal. Node 0 plays the
/// weights (CUBICSPLINE over 1 s); node 1 draws it with fixed weights
/// (0, 1), node 2 with the mesh's (0, 0): a rigid instance.
GltfFile morph_quad() {
  GltfFile g;
  const int p = g.floats({0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0}, "VEC3", 3), n = g.floats({0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0, 1}, "VEC3", 3);
  const int d0 = g.floats({0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0}, "VEC3", 3);
  const int d1 = g.floats({0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 2}, "VEC3", 3), dn1 = g.floats({0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, -1}, "VEC3", 3);
  const std::uint8_t idx[] = {0, 1, 2, 0, 2, 3};
  const int ix = g.accessor(g.view(idx, sizeof idx), 5121, 6, "SCALAR");
  g.doc["meshes"] = json::array({{{"primitives", {{{"attributes", {{"POSITION", p}, {"NORMAL", n}}}, {"indices", ix},
                                                   {"targets", {{{"POSITION", d0}}, {{"POSITION", d1}, {"NORMAL", dn1}}}}}}},
                                  {"weights", {0, 0}}}});
  g.doc["nodes"] = json::array({{{"mesh", 0}}, {{"mesh", 0}, {"weights", {0, 1}}, {"translation", {5, 0, 0}}}, {{"mesh", 0}, {"translation", {-5, 0, 0}}}});
  const int times = g.floats({0.0f, 1.0f}, "SCALAR", 1);
  // Per key: in-tangents (2), values (2), out-tangents (2). Target 0: 0 to 1
  // with out-tangent 2; target 1: 1 to 0, flat.
  const int w = g.floats({0, 0, 0, 1, 2, 0, 0, 0, 1, 0, 0, 0}, "SCALAR", 1);
  g.doc["animations"] = json::array({{{"samplers", {{{"input", times}, {"output", w}, {"interpolation", "CUBICSPLINE"}}}},
                                      {"channels", {{{"sampler", 0}, {"target", {{"node", 0}, {"path", "weights"}}}}}}}});
  return g;
}

TEST(GltfDeform, MorphTargetsFollowTheirWeights) {
  const Scene scene = load_gltf(morph_quad().write(temp_dir("gltf_morph"), "q"));
  ASSERT_EQ(scene.frame_count(), 31u);
  const Instancing& inst = *scene.instancing;
  ASSERT_EQ(inst.instances.size(), 3u);
  EXPECT_EQ(inst.meshes[inst.instances[0].mesh].frame_count(), 31u) << "animated weights";
  EXPECT_EQ(inst.meshes[inst.instances[1].mesh].frame_count(), 1u) << "fixed weights (0, 1): deformed once";
  EXPECT_EQ(inst.meshes[inst.instances[2].mesh].frame_count(), 1u) << "weights (0, 0): the mesh as it is";
  EXPECT_NE(dynamic_cast<const StoredFrames*>(inst.meshes[inst.instances[2].mesh].frames.get()), nullptr) << "a rigid mesh, not deformed";
  EXPECT_NE(dynamic_cast<const gltf::DeformFrames*>(inst.meshes[inst.instances[1].mesh].frames.get()), nullptr);
  std::vector<Vec3> p, n;
  // Hermite by hand at u = 0.5: h00 = h01 = 0.5, h10 = 0.125, h11 = -0.125:
  // target 0: 0.125 x 2 + 0.5 x 1 = 0.75; target 1: 0.5 x 1 = 0.5.
  inst.meshes[inst.instances[0].mesh].frames->positions(15, p);
  inst.meshes[inst.instances[0].mesh].frames->normals(15, n);
  EXPECT_NEAR(p[2].z, 0.75f, 1e-6f);
  EXPECT_NEAR(p[3].z, 2 * 0.5f, 1e-6f);
  EXPECT_EQ(p[0], (Vec3{0, 0, 0}));
  expect_near(n[3], normalize(Vec3{0.5f, 0, 0.5f}), 1e-6f, "normal of vertex 3: (0, 0, 1) + 0.5 (1, 0, -1)");
  inst.meshes[inst.instances[0].mesh].frames->positions(30, p);
  EXPECT_NEAR(p[2].z, 1.0f, 1e-6f);
  EXPECT_NEAR(p[3].z, 0.0f, 1e-6f);
  inst.meshes[inst.instances[1].mesh].frames->positions(0, p);
  EXPECT_NEAR(p[3].z, 2.0f, 1e-6f) << "the node's weights (0, 1) win over the mesh's";
  std::vector<Affine> transforms;
  inst.transforms(0, transforms);
  EXPECT_EQ(transforms[1].point({0, 0, 0}), (Vec3{5, 0, 0})) << "a morphed node keeps its transform";
}

// A morph target of normals alone moves no vertex and turns the normals
// (the fuzzer's find: its empty position deltas were read).
TEST(GltfDeform, ATargetOfNormalsAloneTurnsOnlyNormals) {
  GltfFile g = morph_quad();
  g.doc["meshes"][0]["primitives"][0]["targets"][0].erase("POSITION");
  g.doc["meshes"][0]["primitives"][0]["targets"][0]["NORMAL"] = g.floats({1, 0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0}, "VEC3", 3);
  g.doc["nodes"] = json::array({{{"mesh", 0}, {"weights", {1, 0}}}});
  g.doc.erase("animations");
  const Scene scene = load_gltf(g.write(temp_dir("gltf_normal_target"), "n"));
  std::vector<Vec3> p, n;
  scene.instancing->meshes.at(0).frames->positions(0, p);
  scene.instancing->meshes.at(0).frames->normals(0, n);
  EXPECT_EQ(p[2], (Vec3{1, 1, 0}));
  expect_near(n[2], normalize(Vec3{1, 0, 1}), 1e-6f, "(0, 0, 1) + (1, 0, 0)");
}

// Every structure traces the skinned and morphed frames as brute force on
// the flattened soup.
TEST(GltfDeform, TracesAsBruteForce) {
  const std::string dir = temp_dir("gltf_deform_trace");
  for (const std::string& path : {skinned_cylinder().write(dir, "c"), morph_quad().write(dir, "q")}) {
    SCOPED_TRACE(path);
    const Scene scene = load_gltf(path);
    Scene flat = scene;
    flatten_instances(flat);
    expect_frames_like_flat_soup(scene, flat, {"bvh", "bvh8", "sbih", "kdtree"}, {0, 13, 30}, sanitized_scale(400, 5), 11, 1.0f, 50);
  }
}

// --animation picks one animation by index or name; --camera a camera; the
// point light of KHR_lights_punctual is the scene's light.
TEST(GltfDeform, AnimationCameraAndLightChoices) {
  GltfFile g = skinned_cylinder();
  // A second animation, "slide", of 2 s moving node 1 by (0, 0, 4).
  const int times = g.floats({0.0f, 2.0f}, "SCALAR", 1), slide = g.floats({0, 0, 0, 0, 0, 4}, "VEC3", 3);
  g.doc["animations"].push_back({{"name", "slide"}, {"samplers", {{{"input", times}, {"output", slide}}}},
                                 {"channels", {{{"sampler", 0}, {"target", {{"node", 1}, {"path", "translation"}}}}}}});
  // Two cameras: node 3 (at z = 10, still) and node 4 (animated by "slide" through its parent node 1).
  g.doc["cameras"] = json::array({{{"type", "perspective"}, {"name", "front"}, {"perspective", {{"yfov", 0.5}, {"znear", 0.1}}}},
                                  {{"type", "perspective"}, {"name", "follow"}, {"perspective", {{"yfov", 1.0}, {"znear", 0.1}}}}});
  g.doc["nodes"].push_back({{"camera", 0}, {"translation", {0, 1, 10}}});
  g.doc["nodes"].push_back({{"camera", 1}, {"translation", {0, 1, 8}}, {"name", "follower"}});
  g.doc["nodes"][1]["children"] = {2, 4};
  g.doc["nodes"].push_back({{"extensions", {{"KHR_lights_punctual", {{"light", 0}}}}}, {"translation", {3, 4, 5}}});
  g.doc["extensions"] = {{"KHR_lights_punctual", {{"lights", {{{"type", "point"}, {"color", {1, 0.5, 0.25}}, {"intensity", 20}}}}}}};
  g.doc["extensionsUsed"] = {"KHR_lights_punctual"};
  g.doc["scenes"] = json::array({{{"nodes", {0, 1, 3, 5}}}});
  const std::string path = g.write(temp_dir("gltf_choice"), "c");
  const Scene all = load_gltf(path);
  EXPECT_EQ(all.frame_count(), 61u) << "both animations: 2 s";
  EXPECT_TRUE(all.has_camera && all.camera_given);
  EXPECT_EQ(all.camera.eye, (Vec3{0, 1, 10})) << "the first camera in node order: node 3's";
  EXPECT_NEAR(all.camera.fov_y, 0.5f * 180 / kPi, 1e-4f);
  EXPECT_TRUE(all.frame_cameras.empty()) << "node 3 does not move";
  ASSERT_TRUE(all.has_light);
  EXPECT_EQ(all.light.position, (Vec3{3, 4, 5}));
  EXPECT_EQ(all.light.color, (Vec3{1, 0.5f, 0.25f}));
  EXPECT_EQ(all.light.intensity, 20.0f);
  GltfOptions o;
  o.animation = "bend";
  EXPECT_EQ(load_gltf(path, o).frame_count(), 31u);
  o.animation = "1";
  o.camera = "follower";
  const Scene slid = load_gltf(path, o);
  EXPECT_EQ(slid.frame_count(), 61u);
  ASSERT_EQ(slid.frame_cameras.size(), 61u) << "node 4 moves with node 1";
  expect_near(slid.camera_at(0).eye, Vec3{0, 1, 8}, 1e-5f, "at the start: node 4's (0, 1, 8)");
  expect_near(slid.camera_at(30).eye, Vec3{0, 1, 10}, 1e-5f, "half way: node 1 moved (0, 0, 2)");
  expect_near(slid.camera_at(30).look_at, Vec3{0, 1, 9}, 1e-5f, "it looks down its -z");
  LoadOptions lo;
  lo.gltf_camera = "front";
  EXPECT_EQ(load_scene_path(path, lo).camera.eye, (Vec3{0, 1, 10}));
  o.animation = "walk";
  expect_error([&] { load_gltf(path, o); }, {"c.gltf: animations: no animation 'walk'", "0 (bend), 1 (slide)"});
  o.animation = "all";
  o.camera = "none";
  expect_error([&] { load_gltf(path, o); }, {"c.gltf", "no perspective camera 'none'"});
}

// A skinned and a morphed scene render the same images on 1, 2 and 3
// threads, refitted between rebuilds (-fpb 3), through the command line.
TEST(GltfDeform, ImagesAreTheSameForAnyThreadCount) {
  const std::string dir = temp_dir("gltf_threads");
  for (const std::string& path : {skinned_cylinder().write(dir, "c"), morph_quad().write(dir, "q")}) {
    std::vector<std::string> first;
    for (const int th : {1, 2, 3}) {
      const std::string out = dir + "/out" + std::to_string(th);
      std::string log;
      ASSERT_EQ(run_command(std::string(ATRACER_BINARY) + " render --scene " + path + " --structure bvh8 --frames 0:6 -fpb 3 -res 32 24 -q -save --out " +
                                out + " -th " + std::to_string(th),
                            &log),
                0)
          << log;
      for (int f = 0; f <= 6; ++f) {
        char name[32];
        std::snprintf(name, sizeof name, "/frame_%05d.png", f);
        const std::string png = read_text(out + name);
        if (th == 1) first.push_back(png);
        else EXPECT_EQ(png, first[static_cast<std::size_t>(f)]) << path << " frame " << f << " at " << th << " threads";
      }
    }
    EXPECT_NE(first.front(), first.back()) << path << ": it moves";
  }
}

// Skinning a mesh of more than three chunks (16,384 vertices each) gives
// the same bits on 1, 2 and 3 threads, given or through LoopThreads.
TEST(GltfDeform, SkinningIsTheSameOnAnyThreadCount) {
  GltfFile g = skinned_cylinder();
  // 60,000 vertices: the cylinder's 40, repeated (joints and weights alike), under one triangle list.
  constexpr std::size_t kCopies = 1500;
  std::vector<float> pos, nrm;
  std::vector<std::uint8_t> joints, weights;
  for (std::size_t k = 0; k < kCopies; ++k)
    for (int r = 0; r < kRings; ++r)
      for (int s = 0; s < kSides; ++s) {
        const float a = 2 * kPi * static_cast<float>(s) / kSides + 0.001f * static_cast<float>(k), y = 0.5f * static_cast<float>(r);
        pos.insert(pos.end(), {0.5f * std::cos(a), y + 1e-4f * static_cast<float>(k), 0.5f * std::sin(a)});
        nrm.insert(nrm.end(), {std::cos(a), 0, std::sin(a)});
        joints.insert(joints.end(), {0, 1, 0, 0});
        const auto w = static_cast<std::uint8_t>(std::min(255, 64 * r));
        weights.insert(weights.end(), {static_cast<std::uint8_t>(255 - w), w, 0, 0});
      }
  std::vector<std::uint32_t> idx;
  for (std::uint32_t v = 0; v + 2 < pos.size() / 3; v += 3) idx.insert(idx.end(), {v, v + 1, v + 2});
  const int p = g.floats(pos, "VEC3", 3), n = g.floats(nrm, "VEC3", 3);
  const int j = g.accessor(g.view(joints.data(), joints.size()), 5121, joints.size() / 4, "VEC4");
  const int w = g.accessor(g.view(weights.data(), weights.size()), 5121, weights.size() / 4, "VEC4");
  g.doc["accessors"][static_cast<std::size_t>(w)]["normalized"] = true;
  const int ix = g.accessor(g.view(idx.data(), idx.size() * 4), 5125, idx.size(), "SCALAR");
  g.doc["meshes"][0]["primitives"][0] = {{"attributes", {{"POSITION", p}, {"NORMAL", n}, {"JOINTS_0", j}, {"WEIGHTS_0", w}}}, {"indices", ix}};
  const Scene scene = load_gltf(g.write(temp_dir("gltf_skin_threads"), "big"));
  const auto* d = dynamic_cast<const gltf::DeformFrames*>(scene.instancing->meshes.at(0).frames.get());
  ASSERT_NE(d, nullptr);
  std::vector<Vec3> p1, n1, p2, n2;
  d->evaluate(0.4f, p1, n1, 1);
  ASSERT_EQ(p1.size(), kCopies * kRings * kSides);
  for (const unsigned th : {2u, 3u}) {
    d->evaluate(0.4f, p2, n2, th);
    EXPECT_TRUE(p1 == p2 && n1 == n2) << th << " threads";
  }
  const LoopThreads three(3);
  d->positions(12, p2);  // frame 12 is 0.4 s
  EXPECT_TRUE(p1 == p2);
  std::vector<Vec3> bind;
  d->evaluate(0, bind, n2, 2);
  EXPECT_FALSE(p1 == bind) << "it bends";
}

// Cases the spec allows: a mesh drawn by a rigid node and a skinned one (one
// read, two uses); a joint beyond the skin on a weight of 0; a morph target
// of no deltas at all.
TEST(GltfDeform, OneMeshRigidAndSkinnedAndOtherLegalCorners) {
  GltfFile g = skinned_cylinder();
  g.doc["nodes"].push_back({{"mesh", 0}, {"translation", {0, 0, 5}}});
  g.doc["scenes"][0]["nodes"] = {0, 1, 3};
  const std::string dir = temp_dir("gltf_corners");
  const Scene scene = load_gltf(g.write(dir, "both"));
  ASSERT_EQ(scene.instancing->instances.size(), 2u);
  const Instancing& inst = *scene.instancing;
  EXPECT_NE(dynamic_cast<const gltf::DeformFrames*>(inst.meshes[inst.instances[0].mesh].frames.get()), nullptr);
  EXPECT_NE(dynamic_cast<const StoredFrames*>(inst.meshes[inst.instances[1].mesh].frames.get()), nullptr);
  std::vector<Vec3> a, b;
  inst.meshes[inst.instances[1].mesh].frames->positions(0, b);
  inst.meshes[inst.instances[0].mesh].frames->positions(0, a);
  EXPECT_EQ(a, b) << "the bind pose: the same vertices either way";
  // Joint 9 on a weight of 0: the skin's joints are checked only where weighted.
  std::vector<std::uint8_t> j4;
  for (int r = 0; r < kRings; ++r)
    for (int s = 0; s < kSides; ++s) j4.insert(j4.end(), {0, 1, 9, 9});
  g.doc["meshes"][0]["primitives"][0]["attributes"]["JOINTS_0"] = g.accessor(g.view(j4.data(), j4.size()), 5121, j4.size() / 4, "VEC4");
  EXPECT_EQ(load_gltf(g.write(dir, "far")).instancing->meshes.size(), 2u);
  // A target of no deltas, weighted 1.
  GltfFile q = morph_quad();
  q.doc["meshes"][0]["primitives"][0]["targets"][0] = json::object();
  q.doc["nodes"] = json::array({{{"mesh", 0}, {"weights", {1, 0}}}});
  q.doc.erase("animations");
  const Scene e = load_gltf(q.write(dir, "empty"));
  e.instancing->meshes.at(0).frames->positions(0, a);
  EXPECT_EQ(a[2], (Vec3{1, 1, 0}));
  // A light index that is no whole number is an error, not a conversion.
  GltfFile l = morph_quad();
  l.doc["nodes"].push_back({{"extensions", {{"KHR_lights_punctual", {{"light", 1e300}}}}}});
  l.doc["extensions"] = {{"KHR_lights_punctual", {{"lights", {{{"type", "point"}}}}}}};
  l.doc["scenes"] = json::array({{{"nodes", {0, 3}}}});
  expect_error([&] { load_gltf(l.write(dir, "light")); }, {"light.gltf: nodes[3].extensions.KHR_lights_punctual.light: is not a light's index (a whole number)"});
}

TEST(GltfDeform, BadSkinsAndWeightsNameTheirJsonPath) {
  const std::string dir = temp_dir("gltf_bad_skin");
  {
    GltfFile g = skinned_cylinder();
    g.doc["skins"][0]["joints"] = {1};  // joint 1 lies beyond a skin of one joint
    expect_error([&] { load_gltf(g.write(dir, "a")); },
                 {"a.gltf: meshes[0].primitives[0].attributes.JOINTS_0: vertex 16's joint 1 is beyond the 1 joints of skins[0]"});
  }
  {
    GltfFile g = skinned_cylinder();
    g.doc["skins"][0]["inverseBindMatrices"] = g.floats(std::vector<float>(16, 0.0f), "MAT4", 16);
    expect_error([&] { load_gltf(g.write(dir, "b")); }, {"b.gltf: skins[0].inverseBindMatrices: 1 matrices for 2 joints"});
  }
  {
    GltfFile g = morph_quad();
    g.doc["nodes"][1]["weights"] = {0, 1, 2};
    expect_error([&] { load_gltf(g.write(dir, "c")); }, {"c.gltf: nodes[1].weights: 3 weights for a mesh of 2 morph targets"});
  }
  {
    GltfFile g = morph_quad();
    g.doc["meshes"][0]["primitives"].push_back(g.doc["meshes"][0]["primitives"][0]);
    g.doc["meshes"][0]["primitives"][1]["targets"].erase(1);
    expect_error([&] { load_gltf(g.write(dir, "d")); }, {"d.gltf: meshes[0].primitives[1].targets: 1 morph targets where primitives[0] has 2"});
  }
}

}  // namespace
}  // namespace atracer::test
