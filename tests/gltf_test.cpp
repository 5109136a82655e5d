// glTF 2.0 scenes (issue 45, first part): files generated here, through
// tinygltf, load as a scene of instances alone: one mesh per glTF mesh,
// an instance per node that draws one, placed by the node tree and its
// LINEAR, STEP and CUBICSPLINE channels at frame k / 30 s; strips and fans
// triangulated, u8/u16/u32 and absent indices, strided and sparse
// accessors; hits equal brute force on the flattened soup; BART-style
// bad files are errors naming the JSON path. The Khronos BoxAnimated sample
// from the shared scenes loads and plays its 3.7 s.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>

#include "atracer/accel/two_level/instanced_accel.h"
#include "atracer/scene/catalog.h"
#include "atracer/scene/gltf_loader.h"
#include "atracer/scene/instanced_frame.h"
#include "atracer/scene/instancing.h"
#include "atracer/scene/texture.h"
#include "gltf_writer.h"
#include "test_util.h"
#include "two_level_util.h"

namespace atracer::test {
namespace {

using nlohmann::json;

/// Two meshes: a quad (u16 indices) drawn by two nodes, and a fan of 4
/// triangles (mode 6, no indices); node 2 carries node 1 and moves.
GltfFile animated_file(const char* interpolation) {
  GltfFile g;
  const std::vector<float> quad = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
  const std::uint16_t qi[] = {0, 1, 2, 0, 2, 3};
  const int qp = g.floats(quad, "VEC3", 3), qx = g.accessor(g.view(qi, sizeof qi), 5123, 6, "SCALAR");
  std::vector<float> fan = {0, 0, 0};
  for (int k = 0; k <= 4; ++k) fan.insert(fan.end(), {std::cos(0.5f * static_cast<float>(k)), std::sin(0.5f * static_cast<float>(k)), 0.5f});
  const int fp = g.floats(fan, "VEC3", 3);
  g.doc["meshes"] = json::array({{{"primitives", {{{"attributes", {{"POSITION", qp}}}, {"indices", qx}}}}},
                                 {{"primitives", {{{"attributes", {{"POSITION", fp}}}, {"mode", 6}}}}}});
  g.doc["nodes"] = json::array({{{"mesh", 0}, {"translation", {2, 0, 0}}},
                                {{"mesh", 0}, {"scale", {1, 2, 1}}},
                                {{"children", {1}}, {"translation", {0, 0, -1}}},
                                {{"mesh", 1}, {"rotation", {0, 0, 0.7071068, 0.7071068}}}});
  g.doc["scenes"] = json::array({{{"nodes", {0, 2, 3}}}});
  g.doc["scene"] = 0;
  const int times = g.floats({0.0f, 2.0f}, "SCALAR", 1);
  const bool cubic = std::string(interpolation) == "CUBICSPLINE";
  // Translation from (0, 0, -1) to (0, 3, -1) over 2 s; cubic: key 0's
  // out-tangent (0, 6, 0), key 1's in-tangent (0, -3, 0) (each key: in, value, out).
  const std::vector<float> values = cubic ? std::vector<float>{0, 0, 0, 0, 0, -1, 0, 6, 0, 0, -3, 0, 0, 3, -1, 0, 0, 0}
                                          : std::vector<float>{0, 0, -1, 0, 3, -1};
  const int out = g.floats(values, "VEC3", 3);
  // Node 3 turns from 90 to 180 degrees about z (LINEAR: slerp).
  const int turn = g.floats({0, 0, 0.7071068f, 0.7071068f, 0, 0, 1, 0}, "VEC4", 4);
  g.doc["animations"] = json::array({{{"samplers", {{{"input", times}, {"output", out}, {"interpolation", interpolation}},
                                                    {{"input", times}, {"output", turn}, {"interpolation", "LINEAR"}}}},
                                      {"channels", {{{"sampler", 0}, {"target", {{"node", 2}, {"path", "translation"}}}},
                                                    {{"sampler", 1}, {"target", {{"node", 3}, {"path", "rotation"}}}}}}}});
  return g;
}

TEST(Gltf, LoadsMeshesInstancesAndTheirNodeAnimation) {
  const std::string dir = temp_dir("gltf_load");
  for (const char* interpolation : {"LINEAR", "STEP", "CUBICSPLINE"}) {
    SCOPED_TRACE(interpolation);
    const Scene scene = load_gltf(animated_file(interpolation).write(dir, interpolation));
    ASSERT_TRUE(scene.instancing && scene.instancing->soupless);
    const Instancing& inst = *scene.instancing;
    EXPECT_EQ(inst.meshes.size(), 2u);
    ASSERT_EQ(inst.instances.size(), 3u) << "nodes 0, 1 (under 2) and 3, depth first";
    EXPECT_EQ(inst.meshes[0].triangle_count(), 2u);
    EXPECT_EQ(inst.meshes[1].triangle_count(), 4u) << "a fan of 6 vertices";
    EXPECT_EQ(scene.frame_count(), 61u) << "floor(2 s x 30) + 1";
    for (const std::size_t f : {0u, 15u, 30u, 60u}) {
      const FrameData frame(scene, f);
      const auto& w = frame.view().instanced->transforms();
      ASSERT_EQ(w.size(), 3u);
      EXPECT_EQ(w[0].point({0, 0, 0}), (Vec3{2, 0, 0}));
      const float u = static_cast<float>(f) / 60.0f, td = 2;  // the keys' gap
      const float h01 = -2 * u * u * u + 3 * u * u, h10 = u * u * u - 2 * u * u + u, h11 = u * u * u - u * u;
      const float y = std::string(interpolation) == "LINEAR" ? 3 * u : std::string(interpolation) == "STEP" ? (f == 60 ? 3.0f : 0.0f)
                                                                     : h01 * 3 + h10 * td * 6 + h11 * td * -3;
      const Vec3 p = w[1].point({1, 1, 0});  // node 2's translation of node 1's (1, 2, 0)
      EXPECT_NEAR(p.x, 1.0f, 1e-5f);
      EXPECT_NEAR(p.y, 2.0f + y, 1e-4f) << f;
      EXPECT_NEAR(p.z, -1.0f, 1e-5f);
      const Vec3 q = w[2].point({1, 0, 0});  // node 3 turned by 90 + 90 u degrees about z (slerp)
      const float angle = 0.5f * 3.14159265f * (1 + u);
      EXPECT_NEAR(q.x, std::cos(angle), 1e-5f) << f;
      EXPECT_NEAR(q.y, std::sin(angle), 1e-5f) << f;
    }
  }
}

// --fps (LoadOptions::fps, catalog "fps") sets the animation's frames: at
// 10 fps the 2 s are 21 frames, and frame 5 is 30 fps's frame 15.
TEST(Gltf, FpsSetsTheFrames) {
  const std::string dir = temp_dir("gltf_fps");
  const std::string path = animated_file("LINEAR").write(dir, "a");
  LoadOptions ten;
  ten.fps = 10;
  const Scene a = load_scene_path(path, ten), b = load_scene_path(path);
  EXPECT_EQ(a.frame_count(), 21u);
  EXPECT_EQ(b.frame_count(), 61u);
  const FrameData fa(a, 5), fb(b, 15);
  EXPECT_EQ(fa.view().instanced->transforms()[1].point({1, 1, 0}), fb.view().instanced->transforms()[1].point({1, 1, 0}));
  const Catalog c = Catalog::parse(R"({"scenes": {"g": {"path": ")" + path + R"(", "fps": 10}}})", "test catalog");
  EXPECT_EQ(c.load("g", "").frame_count(), 21u);
  expect_error([&] { Catalog::parse(R"({"scenes": {"g": {"path": "a.gltf", "fps": 0}}})", "test catalog"); }, {"scenes.g.fps", "[1, 1000]"});
}

// A .glb of the same document loads the same scene as the .gltf: the same
// frames, instances, transforms and (flattened) triangles.
TEST(Gltf, AGlbLoadsAsTheSameGltf) {
  const std::string dir = temp_dir("gltf_glb");
  GltfFile g = animated_file("CUBICSPLINE");
  const Scene a = load_gltf(g.write(dir, "a")), b = load_gltf(g.write_glb(dir, "b"));
  ASSERT_EQ(a.frame_count(), b.frame_count());
  ASSERT_EQ(a.instancing->instances.size(), b.instancing->instances.size());
  Scene fa = a, fb = b;
  flatten_instances(fa);
  flatten_instances(fb);
  for (const std::size_t f : {0u, 17u, 60u}) {
    const FrameData x(fa, f), y(fb, f);
    ASSERT_EQ(x.view().triangle_count(), y.view().triangle_count());
    for (std::size_t t = 0; t < x.view().triangle_count(); ++t) {
      EXPECT_EQ(x.view().triangle(t).p0, y.view().triangle(t).p0);
      EXPECT_EQ(x.view().triangle(t).p2, y.view().triangle(t).p2);
    }
  }
}

TEST(Gltf, TracesAsBruteForceOnItsFlattenedSoup) {
  const std::string dir = temp_dir("gltf_trace");
  const Scene scene = load_gltf(animated_file("LINEAR").write(dir, "a"));
  Scene flat = scene;
  flatten_instances(flat);
  ASSERT_EQ(flat.triangle_count(), 8u);
  expect_frames_like_flat_soup(scene, flat, {"bvh8", "sbih2", "kdtree"}, {0, 10, 45}, sanitized_scale(500, 5), 3, 0.5f, 20);
}

// Accessors as the spec has them: interleaved (byteStride), normalized
// shorts for coordinates, u8 and u32 indices, a strip, and a sparse
// accessor that moves one vertex of a zero-filled one.
TEST(Gltf, ReadsStridedNormalizedSparseAccessorsAndStrips) {
  GltfFile g;
  // Interleaved: position (3 floats) and a pad float: stride 16.
  const std::vector<float> inter = {0, 0, 0, 9, 1, 0, 0, 9, 0, 1, 0, 9, 1, 1, 0, 9};
  const int v = g.view(inter.data(), inter.size() * 4, 16);
  const int pos = g.accessor(v, 5126, 4, "VEC3");
  const std::uint8_t strip[] = {0, 1, 2, 3};
  const int si = g.accessor(g.view(strip, sizeof strip), 5121, 4, "SCALAR");
  const std::int16_t uv[] = {0, 0, 32767, 0, 0, 32767, 32767, 32767};
  const int tc = g.accessor(g.view(uv, sizeof uv), 5122, 4, "VEC2");
  g.doc["accessors"][static_cast<std::size_t>(tc)]["normalized"] = true;
  // Sparse: 3 zero vertices, vertex 1 set to (5, 0, 0) and vertex 2 to (0, 5, 0).
  const std::uint32_t sidx[] = {1, 2};
  const float sval[] = {5, 0, 0, 0, 5, 0};
  const int iv = g.view(sidx, sizeof sidx), vv = g.view(sval, sizeof sval);
  g.doc["accessors"].push_back({{"componentType", 5126}, {"count", 3}, {"type", "VEC3"},
                                {"sparse", {{"count", 2}, {"indices", {{"bufferView", iv}, {"componentType", 5125}}}, {"values", {{"bufferView", vv}}}}}});
  const int sparse = static_cast<int>(g.doc["accessors"].size() - 1);
  g.doc["meshes"] = json::array({{{"primitives", {{{"attributes", {{"POSITION", pos}, {"TEXCOORD_0", tc}}}, {"indices", si}, {"mode", 5}},
                                                  {{"attributes", {{"POSITION", sparse}}}}}}}});
  g.doc["nodes"] = json::array({{{"mesh", 0}}});
  const Scene scene = load_gltf(g.write(temp_dir("gltf_accessors"), "s"));
  const Scene& m = scene.instancing->meshes.at(0);
  ASSERT_EQ(m.triangle_count(), 3u) << "a strip of 4 and a triangle of 3 vertices";
  FrameData f(m, 0);
  const SceneView view = f.view();
  EXPECT_EQ(view.triangle(0).p1, (Vec3{1, 0, 0}));
  EXPECT_EQ(view.triangle(1).p0, (Vec3{0, 1, 0})) << "the strip's second triangle turned: 2, 1, 3";
  EXPECT_EQ(view.triangle(2).p1, (Vec3{5, 0, 0}));
  EXPECT_EQ(view.triangle(2).p2, (Vec3{0, 5, 0}));
  ASSERT_EQ(m.texcoords.size(), 7u);
  EXPECT_NEAR(m.texcoords[3].x, 1.0f, 1e-6f);
  EXPECT_NEAR(m.texcoords[3].y, 0.0f, 1e-6f) << "glTF's v = 1 is atracer's bottom, 0";
}

// Bad files: each error names the file and the JSON path.
// A base colour texture, as an external file (.gltf) and in a buffer view
// (.glb): decoded, its factor multiplied in, and sampled with its sampler's
// wrap modes (CLAMP_TO_EDGE across, MIRRORED_REPEAT down); a missing image
// is an error naming it.
TEST(Gltf, BaseColourTexturesWrapAsTheirSampler) {
  const std::string dir = temp_dir("gltf_texture");
  // A 2 x 2 binary PPM: red, green (top row), blue, white.
  const std::string ppm = std::string("P6 2 2 255\n") + std::string("\xff\x00\x00\x00\xff\x00\x00\x00\xff\xff\xff\xff", 12);
  std::ofstream(dir + "/tex.ppm", std::ios::binary) << ppm;
  for (const bool glb : {false, true}) {
    SCOPED_TRACE(glb ? "glb" : "gltf");
    GltfFile g;
    const int p = g.floats({0, 0, 0, 1, 0, 0, 1, 1, 0}, "VEC3", 3), uv = g.floats({0, 0, 1, 0, 1, 1}, "VEC2", 2);
    g.doc["meshes"] = json::array({{{"primitives", {{{"attributes", {{"POSITION", p}, {"TEXCOORD_0", uv}}}, {"material", 0}}}}}});
    g.doc["nodes"] = json::array({{{"mesh", 0}}});
    g.doc["materials"] = json::array({{{"pbrMetallicRoughness", {{"baseColorFactor", {0.5, 1, 1, 1}}, {"baseColorTexture", {{"index", 0}}}}}}});
    g.doc["textures"] = json::array({{{"source", 0}, {"sampler", 0}}});
    g.doc["samplers"] = json::array({{{"wrapS", 33071}, {"wrapT", 33648}}});
    if (glb) g.doc["images"] = json::array({{{"bufferView", g.view(ppm.data(), ppm.size())}, {"mimeType", "image/png"}}});
    else g.doc["images"] = json::array({{{"uri", "tex.ppm"}}});
    const Scene scene = load_gltf(glb ? g.write_glb(dir, "t") : g.write(dir, "t"));
    ASSERT_EQ(scene.materials.size(), 2u);
    const Texture* t = scene.materials[1].diffuse_map.get();
    ASSERT_NE(t, nullptr);
    // atracer's v = 1 is the image's top row (glTF's v = 0); texel centres at 0.25 and 0.75.
    EXPECT_EQ(t->sample({0.25f, 0.75f}), (Vec3{128.0f / 255, 0, 0})) << "red, its factor 0.5 multiplied in";
    EXPECT_EQ(t->sample({-3.0f, 0.75f}), t->sample({0.25f, 0.75f})) << "clamped across: the left edge";
    EXPECT_EQ(t->sample({7.0f, 0.75f}), t->sample({0.75f, 0.75f})) << "clamped across: the right edge";
    EXPECT_EQ(t->sample({0.75f, 1.25f}), t->sample({0.75f, 0.75f})) << "mirrored down: 1.25 reads 0.75";
    EXPECT_EQ(t->sample({0.25f, 1.75f}), t->sample({0.25f, 0.25f})) << "mirrored down: 1.75 reads 0.25";
    EXPECT_EQ(t->sample({0.25f, 2.25f}), t->sample({0.25f, 0.25f})) << "mirrored down: 2.25 reads 0.25";
  }
  GltfFile g;
  const int p = g.floats({0, 0, 0, 1, 0, 0, 1, 1, 0}, "VEC3", 3);
  g.doc["meshes"] = json::array({{{"primitives", {{{"attributes", {{"POSITION", p}}}, {"material", 0}}}}}});
  g.doc["nodes"] = json::array({{{"mesh", 0}}});
  g.doc["materials"] = json::array({{{"pbrMetallicRoughness", {{"baseColorTexture", {{"index", 0}}}}}}});
  g.doc["textures"] = json::array({{{"source", 0}}});
  g.doc["images"] = json::array({{{"uri", "nowhere.png"}}});
  expect_error([&] { load_gltf(g.write(dir, "m")); }, {"m.gltf: images[0].uri: image 'nowhere.png' could not be read"});
}

// KHR_mesh_quantization: positions as plain (not normalized) shorts and
// normals as normalized bytes, converted as the extension says; a required
// extension of compressed geometry is an error naming it.
TEST(Gltf, QuantizedAttributesAndRequiredExtensions) {
  GltfFile g;
  const std::int16_t p[] = {0, 0, 0, 0, 300, 0, 0, 0, -2, 0, 7, 0};  // three VEC3 padded to 8 bytes each
  const int pv = g.view(p, sizeof p, 8);
  const int pos = g.accessor(pv, 5122, 3, "VEC3");
  const std::int8_t n[] = {0, 0, 127, 0, 0, 0, -127, 0, 0, 127, 0, 0};
  const int nrm = g.accessor(g.view(n, sizeof n, 4), 5120, 3, "VEC3");
  g.doc["accessors"][static_cast<std::size_t>(nrm)]["normalized"] = true;
  g.doc["meshes"] = json::array({{{"primitives", {{{"attributes", {{"POSITION", pos}, {"NORMAL", nrm}}}}}}}});
  g.doc["nodes"] = json::array({{{"mesh", 0}, {"scale", {0.01, 0.01, 0.01}}}});
  g.doc["extensionsUsed"] = {"KHR_mesh_quantization"};
  g.doc["extensionsRequired"] = {"KHR_mesh_quantization"};
  const std::string dir = temp_dir("gltf_quantized");
  const Scene scene = load_gltf(g.write(dir, "q"));
  std::vector<Vec3> v, nv;
  scene.instancing->meshes.at(0).frames->positions(0, v);
  scene.instancing->meshes.at(0).frames->normals(0, nv);
  ASSERT_EQ(v.size(), 3u);
  EXPECT_EQ(v[1], (Vec3{300, 0, 0}));
  EXPECT_EQ(v[2], (Vec3{-2, 0, 7}));
  EXPECT_EQ(nv[0], (Vec3{0, 0, 1}));
  EXPECT_EQ(nv[1], (Vec3{0, 0, -1}));
  g.doc["extensionsRequired"] = {"KHR_mesh_quantization", "KHR_draco_mesh_compression"};
  expect_error([&] { load_gltf(g.write(dir, "d")); }, {"d.gltf: extensionsRequired[1]: 'KHR_draco_mesh_compression' (compressed geometry) is not supported"});
}

TEST(Gltf, BadFilesNameTheirJsonPath) {
  const std::string dir = temp_dir("gltf_bad");
  auto fails = [&](GltfFile g, const std::string& name, const std::vector<std::string>& fragments) {
    SCOPED_TRACE(name);
    const std::string path = g.write(dir, name);
    std::vector<std::string> want = fragments;
    want.push_back(path);
    expect_error([&] { load_gltf(path); }, want);
  };
  GltfFile g = animated_file("LINEAR");
  g.doc["accessors"][0]["count"] = 5;
  fails(g, "beyond_view", {"accessors[0].count: 5 elements of 12 bytes", "beyond buffer view"});
  g = animated_file("LINEAR");
  g.doc["bufferViews"][0]["byteLength"] = 1 << 20;
  fails(g, "view_beyond_buffer", {"bufferViews[0].byteLength", "beyond buffer 0"});
  g = animated_file("LINEAR");
  const std::uint16_t bad[] = {0, 1, 7, 0, 2, 3};
  g.doc["meshes"][0]["primitives"][0]["indices"] = g.accessor(g.view(bad, sizeof bad), 5123, 6, "SCALAR");
  fails(g, "index_beyond", {"index 7 (element 2) is beyond the 4 vertices of meshes[0].primitives[0]"});
  g = animated_file("LINEAR");
  g.doc["nodes"][1]["children"] = {2};
  fails(g, "cycle", {"is its own ancestor (the node graph has a cycle)"});
  g = animated_file("LINEAR");
  g.doc["nodes"][0]["children"] = {1};
  fails(g, "two_parents", {"nodes[1]: has two parents, nodes[0] and nodes[2]"});
  g = animated_file("LINEAR");
  g.doc["nodes"][0]["children"] = {0};
  fails(g, "own_child", {"nodes[0]"});
  g = animated_file("LINEAR");
  g.doc["scenes"][0]["nodes"] = {0, 2, 0};
  fails(g, "twice", {"scenes[0].nodes: node 0 is listed twice"});
  g = animated_file("LINEAR");
  g.doc["nodes"][3]["matrix"] = {1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
  g.doc["nodes"][3].erase("rotation");
  g.doc["animations"][0]["channels"].erase(1);
  fails(g, "singular", {"nodes[3].matrix: cannot be inverted"});
  g = animated_file("LINEAR");
  g.doc["accessors"][0]["type"] = "MAT2";
  fails(g, "mat2", {"accessors[0].type: expected 3 components"});
  g = animated_file("LINEAR");
  g.doc["animations"][0]["samplers"][0]["input"] = g.floats({0.0f, 1.0f, 1.0f}, "SCALAR", 1);
  fails(g, "times", {"animations[0].samplers[0].input: key times must increase: key 2"});
  g = animated_file("LINEAR");
  g.doc["animations"][0]["samplers"][0]["input"] = g.floats({0.0f, std::nanf("")}, "SCALAR", 1);
  fails(g, "nan_time", {"not finite"});
  g = animated_file("LINEAR");
  g.doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = 99;
  fails(g, "no_accessor", {"meshes[0].primitives[0].attributes.POSITION: accessor 99 does not exist"});
  g = animated_file("LINEAR");
  g.doc["accessors"].push_back({{"componentType", 5126}, {"count", 4000000000LL}, {"type", "VEC3"}});
  g.doc["meshes"][1]["primitives"][0]["attributes"]["POSITION"] = g.doc["accessors"].size() - 1;
  fails(g, "huge_count", {"more than any buffer holds"});
  // A buffer outside the file's folder is not read, even where it exists.
  {
    std::filesystem::create_directories(dir + "/sub");
    GltfFile h = animated_file("LINEAR");
    h.write(dir, "outside");  // dir/outside.bin
    h.doc["buffers"][0]["uri"] = "../outside.bin";
    std::ofstream(dir + "/sub/o.gltf") << h.doc.dump();
    expect_error([&] { load_gltf(dir + "/sub/o.gltf"); }, {dir + "/sub/o.gltf", "outside.bin"});
    h.doc["buffers"][0]["uri"] = "outside.bin";
    std::ofstream(dir + "/in.gltf") << h.doc.dump();
    EXPECT_EQ(load_gltf(dir + "/in.gltf").world_triangle_count(), 8u) << "beside the file it is read";
  }
  // A missing external buffer and invalid base64: tinygltf's messages, with the file's name.
  g = animated_file("LINEAR");
  const std::string path = g.write(dir, "missing");
  std::filesystem::remove(dir + "/missing.bin");
  expect_error([&] { load_gltf(path); }, {path, "missing.bin"});
  {
    std::ofstream(dir + "/b64.gltf") << R"({"asset": {"version": "2.0"}, "buffers": [{"byteLength": 8, "uri": "data:application/octet-stream;base64,@@@@!!"}]})";
    expect_error([&] { load_gltf(dir + "/b64.gltf"); }, {dir + "/b64.gltf", "Failed to decode"});
  }
}

// The Khronos BoxAnimated sample (shared scenes): its box and lid are two
// instances, its 3.71 s are 112 frames, and it renders.
TEST(Gltf, TheBoxAnimatedSamplePlays) {
  if (!have_shared_scenes()) GTEST_SKIP() << "../shared/scenes is absent";
  const Scene scene = load_named_or_path(std::string(ATRACER_SHARED_SCENES) + "/gltf/BoxAnimated.gltf");
  ASSERT_TRUE(scene.instancing);
  EXPECT_EQ(scene.instancing->instances.size(), 2u);
  EXPECT_EQ(scene.world_triangle_count(), 254u);
  EXPECT_EQ(scene.frame_count(), 112u);
  const FrameData a(scene, 0), b(scene, 60);
  EXPECT_NE(a.view().instanced->transforms()[1].m[1][3], b.view().instanced->transforms()[1].m[1][3]) << "the inner box moves";
}

}  // namespace
}  // namespace atracer::test
