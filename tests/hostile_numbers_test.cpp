// Hostile numbers (issue 14 and the reviews after it): the one number parser
// and the errors each front end gives with it, vertices that are not finite or
// lie beyond the float arithmetic, degenerate cameras, untraceable rays, and
// materials and lights out of range. One regression test for each bug found by
// independent testing; everything is made in the tests' own temporary folders.
#include <cstdint>
#include <set>
#include <sstream>
#include <string>

#include "atracer/accel/accel.h"
#include "atracer/render/image.h"
#include "atracer/scene/catalog.h"
#include "atracer/util/memory.h"
#include "atracer/util/parse.h"
#include "hostile_util.h"
#include "test_util.h"

namespace atracer::test {
namespace {

// ---------------------------------------------------------------- one number parser

TEST(NumberParser, WholeNumbersFloatsAndRanges) {
  EXPECT_EQ(parse_number<unsigned>("42", "n"), 42u);
  EXPECT_EQ(parse_number<int>("-7", "n"), -7);
  EXPECT_FLOAT_EQ(parse_number<float>("2.5e3", "x"), 2500.0f);
  expect_error([] { parse_number<unsigned>("99999999999999999999", "wait"); }, {"wait: 99999999999999999999 is out of range"});
  expect_error([] { parse_number<unsigned>("-5", "n", 0, 10); }, {"n: -5 is out of range [0, 10]"});
  expect_error([] { parse_number<unsigned>("1e3", "n"); }, {"n: expected a whole number, got '1e3'"});
  expect_error([] { parse_number<unsigned>("", "n"); }, {"n: expected a whole number, got ''"});
  expect_error([] { parse_number<unsigned>(" 5", "n"); }, {"expected a whole number"});
  expect_error([] { parse_number<float>("1e39", "x"); }, {"x: 1e39 is out of range"});
  expect_error([] { parse_number<float>("nan", "x"); }, {"x: expected a number, got 'nan'"});
  expect_error([] { parse_number<double>("inf", "x"); }, {"out of range"});
  expect_error([] { parse_number<unsigned>(std::string(500, '7'), "n"); }, {"..."});
  EXPECT_LT(cap_token(std::string(500, 'x')).size(), 90u);
}

TEST(NumberParser, EveryFrontEndNumberGetsANamedError) {
  const std::string dir = temp_dir("hostile_numbers");
  std::string out;
  // The viewer's script is checked before it opens a window (no display needed).
  EXPECT_EQ(run_command("env -u DISPLAY " + kBin + " view --view-script 'wait 99999999999999999999'", &out), 1) << out;
  EXPECT_NE(out.find("view script: wait: 99999999999999999999 is out of range"), std::string::npos) << out;
  EXPECT_EQ(out.find("stoul"), std::string::npos) << out;
  for (const char* limit : {"17179869184G", "99999999999G", "99999999999999999999", "12Q"}) {
    EXPECT_EQ(run_command(std::string("ATRACER_MEMORY_LIMIT=") + limit + " " + kBin + " --list-structures", &out), 1) << limit;
    EXPECT_NE(out.find("ATRACER_MEMORY_LIMIT"), std::string::npos) << limit << ": " << out;
  }
  EXPECT_EQ(parse_byte_count("16G", "x"), 16ull << 30);
  expect_error([] { parse_byte_count("17179869184G", "L"); }, {"L: '17179869184G' is more bytes than 64 bits can count"});
}

TEST(NumberParser, ByteCountsBeyond64BitsAreErrors) {
  expect_error([] { parse_byte_count("18446744073709551616", "L"); }, {"more bytes than 64 bits can count"});
}

// ---------------------------------------------------------------- non-finite and out-of-range vertices

TEST(InfiniteVertices, PlyValuesAreCheckedAsStoredFloats) {
  const std::string dir = temp_dir("hostile_ply_inf");
  const std::string header =
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\n"
      "element face 1\nproperty list uchar int vertex_indices\nend_header\n";
  for (const char* big : {"1e39", "-1e300", "3.5e38"}) {
    write_text(dir + "/v.ply", header + "0 0 0\n" + big + " 0 0\n0 1 0\n3 0 1 2\n");
    expect_error([&] { load_scene_path(dir + "/v.ply"); }, {"v.ply:11:", "beyond the float range"});
  }
  write_text(dir + "/ok.ply", header + "0 0 0\n3.4e38 0 0\n0 1 0\n3 0 1 2\n");  // the largest floats still load
  EXPECT_EQ(load_scene_path(dir + "/ok.ply").triangle_count(), 1u);
  // Binary doubles.
  std::string bin = "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty double x\nproperty double y\n"
                    "property double z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";
  const double v[9] = {0, 0, 0, 1e300, 0, 0, 0, 1, 0};
  bin.append(reinterpret_cast<const char*>(v), sizeof v);
  const unsigned char n = 3;
  const std::int32_t f[3] = {0, 1, 2};
  bin.append(reinterpret_cast<const char*>(&n), 1);
  bin.append(reinterpret_cast<const char*>(f), sizeof f);
  write_text(dir + "/b.ply", bin);
  expect_error([&] { load_scene_path(dir + "/b.ply"); }, {"b.ply:", "vertex 1 has a coordinate beyond the float range"});
}

TEST(InfiniteVertices, NonFiniteVerticesFromAnyParserOrTransformAreErrors) {
  const std::string dir = temp_dir("hostile_nonfinite");
  // strtof reads 1e-2147483649 as 0, tinyobjloader as inf: the value as stored counts.
  write_text(dir + "/e.obj", "v 0 0 0\nv 1e-2147483649 0 0\nv 0 1 0\nf 1 2 3\n");
  expect_error([&] { load_scene_path(dir + "/e.obj"); }, {"e.obj:2:", "vertex 2 is not finite"});
  // An AFF scale of 3e38 makes inf of finite vertices.
  write_text(dir + "/x.aff", "xs 3e38 3e38 3e38 0 1 0 0 0 0 0 { p 3 10 0 0 0 10 0 0 0 0 }\n");
  std::string out;
  EXPECT_EQ(run_command(kBin + " info --scene " + dir + "/x.aff", &out), 1) << out;
  EXPECT_NE(out.find("x.aff: frame 0: vertex 0 is not finite"), std::string::npos) << out;
  // -LLONG_MIN overflowed in the relative-index check (UBSan).
  write_text(dir + "/n.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -9223372036854775808 1 2\n");
  expect_error([&] { load_scene_path(dir + "/n.obj"); }, {"n.obj:4:", "reaches before the first one"});
}

TEST(Coordinates, VerticesBeyondTheFloatArithmeticAreErrorsAndQueryNeedsNoCamera) {
  // The accepted range's ends are tested in coordinate_range_test.cpp; here the CLI's messages.
  const std::string dir = temp_dir("hostile_big_coords");
  write_text(dir + "/big.obj", "v -1e19 -1e19 0\nv 1e19 -1e19 0\nv 0 1e19 0\nf 1 2 3\n");
  std::string out;
  EXPECT_EQ(run_command(kBin + " info --scene " + dir + "/big.obj", &out), 1) << out;
  EXPECT_NE(out.find("lies beyond +-1e10"), std::string::npos) << out;
  // The issue's triangle at +-1e14 (missed by every structure, a hit at inf from Embree) is refused at load.
  write_text(dir + "/e14.obj", "v -1e14 -1e14 0\nv 1e14 -1e14 0\nv 0 1e14 0\nf 1 2 3\n");
  write_text(dir + "/r.txt", "0 0 1e12 0 0 -1\n");
  EXPECT_EQ(run_command(kBin + " query --scene " + dir + "/e14.obj --rays " + dir + "/r.txt", &out), 1) << out;
  EXPECT_NE(out.find("lies beyond +-1e10"), std::string::npos) << out;
  // 1e10 loads, is hit by every structure from 1e12 away, and renders with its automatic camera.
  write_text(dir + "/wide.obj", "v -1e10 -1e10 0\nv 1e10 -1e10 0\nv 0 1e10 0\nf 1 2 3\n");
  for (const std::string& s : accel_names()) {
    ASSERT_EQ(run_command(kBin + " query --scene " + dir + "/wide.obj --structure " + s + " --rays " + dir + "/r.txt", &out), 0)
        << s << ": " << out;
    std::istringstream line(out.substr(out.rfind('\n', out.size() - 2) + 1));
    double t = 0;
    std::uint32_t prim = 1;
    ASSERT_TRUE(line >> t >> prim) << s << ": " << out;
    EXPECT_NEAR(t, 1e12, 1e6) << s;
    EXPECT_EQ(prim, 0u) << s;
  }
  EXPECT_EQ(run_command(kBin + " --scene " + dir + "/wide.obj -res 8 8 -q", &out), 0) << out;
  // A scene 1e-8 across is in the range and its automatic camera sees it (a
  // floor of 1e-6 on the framing radius gave a blank image).
  write_text(dir + "/tiny.obj", "v 0 0 0\nv 1e-8 0 0\nv 0 1e-8 0\nf 1 2 3\n");
  ASSERT_EQ(run_command(kBin + " --scene " + dir + "/tiny.obj -res 16 16 -q -save --out " + dir + "/tiny", &out), 0) << out;
  const Image img = read_image(dir + "/tiny/frame_00000.png");
  std::set<std::uint32_t> colours;
  for (std::size_t i = 0; i < img.rgb.size(); i += 3)
    colours.insert(static_cast<std::uint32_t>(img.rgb[i]) << 16 | static_cast<std::uint32_t>(img.rgb[i + 1]) << 8 | img.rgb[i + 2]);
  EXPECT_GT(colours.size(), 1u) << "the triangle is in the picture";
  // Rays from 1e8 scene sizes away: single precision cannot resolve the triangle, and query says so.
  write_text(dir + "/far.txt", "1e-9 1e-9 1 0 0 -1\n1e-9 1e-9 1e-7 0 0 -1\n");
  ASSERT_EQ(run_command(kBin + " query --scene " + dir + "/tiny.obj --rays " + dir + "/far.txt", &out), 0) << out;
  EXPECT_NE(out.find("1 ray(s) start more than 1e5 scene sizes from the scene"), std::string::npos) << out;
  EXPECT_NE(out.find("the first is ray 0"), std::string::npos) << out;
}

// ---------------------------------------------------------------- degenerate cameras and rays

TEST(Cameras, DegenerateCamerasAreErrorsForEveryStructure) {
  const std::string dir = temp_dir("hostile_cameras");
  const std::pair<const char*, const char*> cases[] = {
      {R"("eye": [1, 2, 3], "look_at": [1, 2, 3])", "the eye and the look-at point coincide"},
      {R"("eye": [0, 5, 0], "look_at": [0, 0, 0], "up": [0, -2, 0])", "parallel to the view direction"},
      {R"("eye": [1e38, 0, 0], "look_at": [0, 0, 0])", "the eye is not a finite point within 1e12"},
      {R"("eye": [0, 0, 5], "look_at": [0, 0, 0], "fov": 180)", "field of view"},
      {R"("eye": [0, 0, 5], "look_at": [0, 0, 0], "up": [0, 0, 0])", "the up vector is zero or too short"},
  };
  int k = 0;
  for (const auto& [camera, message] : cases) {
    const std::string cat = dir + "/c" + std::to_string(k++) + ".json";
    write_text(cat, std::string("{\"scenes\": {\"t\": {\"generator\": \"random\", \"params\": {\"triangles\": 50}, \"camera\": {") +
                        camera + "}}}}");
    for (const std::string& s : accel_names()) {
      std::string out;
      EXPECT_EQ(run_command(kBin + " --catalog " + cat + " -scn t --structure " + s + " -res 8 8 -q", &out), 1) << s << out;
      EXPECT_NE(out.find(message), std::string::npos) << s << ": " << out;
    }
  }
  Camera c;
  c.eye = c.look_at;
  expect_error([&] { validate_camera(c, "here"); }, {"here: the eye and the look-at point coincide"});
}

TEST(Rays, NegativeAndInfiniteTminAreMissesForEveryStructureIncludingEmbree) {
  const std::string dir = temp_dir("hostile_tmin");
  write_quad_obj(dir + "/quad.obj");
  write_text(dir + "/rays.txt",
             "0.25 0.25 1 0 0 -1 -1 100\n0.25 0.25 1 0 0 -1 -inf inf\n0.25 0.25 2e18 0 0 -1\n0.25 0.25 1 0 0 -2e18\n"
             "0.25 0.25 1 0 0 -1 0 inf\n");
  std::string reference;
  for (const std::string& s : accel_names()) {
    for (const char* any : {"", " --any"}) {
      std::string out;
      const std::string hits = dir + "/hits_" + s + (any[0] ? "_any" : "");
      ASSERT_EQ(run_command(kBin + " query --scene " + dir + "/quad.obj --structure " + s + any + " --rays " + dir +
                                "/rays.txt --hits " + hits,
                            &out),
                0)
          << s << ": " << out;  // Embree aborted with exit 134 here
      EXPECT_NE(out.find("4 ray(s) cannot be traced"), std::string::npos) << out;
      const std::string text = read_text(hits);
      if (!any[0]) {
        EXPECT_EQ(text.substr(0, 20), "miss\nmiss\nmiss\nmiss\n") << s;
        if (reference.empty()) reference = text;
        if (s.starts_with("embree"))
          expect_hits_near(text, reference, 1e-6, s);
        else
          EXPECT_EQ(text, reference) << s;  // one triangle test: bit-identical
      } else {
        EXPECT_EQ(text, "0\n0\n0\n0\n1\n") << s;
      }
    }
  }
  Ray r;
  r.dir = {0, 0, 1};
  EXPECT_TRUE(ray_is_traceable(r));
  r.tmin = -0.5f;
  EXPECT_FALSE(ray_is_traceable(r));
  r.tmin = 0;
  r.org.x = 1e19f;
  EXPECT_FALSE(ray_is_traceable(r));
}

TEST(Rays, SubnormalDirectionsAndInfiniteTminAreUntraceableForAll) {
  const std::string dir = temp_dir("hostile_subnormal");
  write_quad_obj(dir + "/quad.obj");
  write_text(dir + "/r.txt", "0.2 0.2 -1 0 0 1e-40\n0.2 0.2 -1 0 0 1e-45\n0.2 0.2 1 0 0 -1 inf inf\n0.2 0.2 1 1e-40 0 -1\n");
  for (const std::string& s : accel_names()) {
    std::string out;
    ASSERT_EQ(run_command(kBin + " query --scene " + dir + "/quad.obj --structure " + s + " --rays " + dir + "/r.txt", &out), 0) << out;
    EXPECT_NE(out.find("3 ray(s) cannot be traced"), std::string::npos) << s << ": " << out;  // Embree gave -nan hits
    EXPECT_EQ(out.find("nan"), std::string::npos) << s << ": " << out;
    const std::size_t hits = out.find("miss\nmiss\nmiss\n");
    ASSERT_NE(hits, std::string::npos) << s << ": " << out;
    std::istringstream last(out.substr(hits + 15));
    double t = 0;
    std::uint32_t prim = 1;
    ASSERT_TRUE(last >> t >> prim) << s << ": " << out;
    EXPECT_NEAR(t, 1.0, 1e-6) << s;  // Embree's AVX2 kernel gives 0.99999994
    EXPECT_EQ(prim, 0u) << s;
  }
}

// ---------------------------------------------------------------- materials and lights

TEST(Materials, MaterialsAndLightsOutOfRangeNeverGiveNanPixels) {
  const std::string dir = temp_dir("hostile_materials");
  // transmittance 1, ior -1 (Whitted used to write NaN radiance), then a negative Kd.
  write_text(dir + "/m.aff", "f 1 1 1 1 0 1 1 -1\np 3 0 0 0 1 0 0 0 1 0\nf -1 1 1 1 0 1 0 1.5\np 3 0 0 1 1 0 1 0 1 1\n");
  const Scene s = load_scene_path(dir + "/m.aff");
  for (const Material& m : s.materials) {
    EXPECT_GT(m.ior, 0.0f);
    EXPECT_GE(m.diffuse.x, 0.0f);
  }
  std::string warned;
  for (const auto& w : s.warnings) warned += w + "\n";
  EXPECT_NE(warned.find("index of refraction clamped"), std::string::npos) << warned;
  EXPECT_NE(warned.find("diffuse colour"), std::string::npos) << warned;
  const std::pair<const char*, const char*> catalogs[] = {
      {R"("light": {"position": [0, 5, 5], "color": [1e38, 1e38, 1e38], "intensity": 1e38})", "light.color: expected components in [0, 1e30]"},
      {R"("light": {"position": [0, 5, 5], "intensity": -1})", "light.intensity: expected a number in [0, 1e30]"},
      {R"("sky": [-1, 0, 0])", "sky: expected components in [0, 1e30]"},
  };
  for (const auto& [entry, message] : catalogs) {
    write_text(dir + "/c.json", std::string(R"({"scenes": {"t": {"generator": "random", )") + entry + "}}}");
    std::string out;
    EXPECT_EQ(run_command(kBin + " info --catalog " + dir + "/c.json -scn t", &out), 1) << out;
    EXPECT_NE(out.find(message), std::string::npos) << out;
  }
}

}  // namespace
}  // namespace atracer::test
