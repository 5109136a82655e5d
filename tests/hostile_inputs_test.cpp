// Hostile inputs (issue 14 and the reviews after it): frame patterns with `%`
// and glob characters, OBJ faces, PLY properties, catalog and bench JSON,
// textures, devices and FIFOs given as inputs, interrupted loads and inputs
// too large for memory. One regression test for each bug found by independent
// testing; everything is made in the tests' own temporary folders.
#include <sys/stat.h>

#include <atomic>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <limits>
#include <numbers>
#include <string>
#include <vector>

#include "atracer/scene/catalog.h"
#include "atracer/scene/obj_loader.h"
#include "atracer/scene/texture.h"
#include "atracer/util/file_io.h"
#include "hostile_util.h"
#include "test_util.h"

namespace fs = std::filesystem;

namespace atracer::test {
namespace {

// ---------------------------------------------------------------- frame patterns and frame folders

TEST(FramePatterns, OnlyOneIntegerConversionIsAPattern) {
  EXPECT_TRUE(FramePattern::parse("f_%d.obj"));
  EXPECT_TRUE(FramePattern::parse("f_%04d.obj"));
  EXPECT_TRUE(FramePattern::parse("f_%3d.obj"));
  EXPECT_EQ(FramePattern::parse("f_%04d.obj")->name(7), "f_0007.obj");
  EXPECT_EQ(FramePattern::parse("f_%3d.obj")->name(7), "f_  7.obj");
  EXPECT_EQ(FramePattern::parse("f_%d.obj")->name(12345), "f_12345.obj");
  for (const char* literal : {"x%n.obj", "x%s.obj", "lit%%.obj", "100%.obj", "%d%d.obj", "a%ld.obj", "%123d.obj", "%x.obj"})
    EXPECT_FALSE(FramePattern::parse(literal)) << literal;
}

TEST(FramePatterns, PercentSignsInPathsAreLiteralAndNeverCrash) {
  const std::string dir = temp_dir("hostile_percent");
  std::string out;
  // These crashed (SIGSEGV), read garbage or looped for ever allocating.
  for (const char* name : {"x%n.obj", "x%s%s%s%s.obj", "lit%%.obj"}) {
    const int code = run_command("timeout 30 " + kBin + " info --scene '" + dir + "/" + name + "'", &out);
    EXPECT_EQ(code, 1) << name << ": " << out;
    EXPECT_NE(out.find(std::string(name) + ": no such file or directory"), std::string::npos) << out;
  }
  // A real file named 100%.obj loads.
  write_quad_obj(dir + "/100%.obj");
  ASSERT_EQ(run_command(kBin + " info --scene '" + dir + "/100%.obj'", &out), 0) << out;
  EXPECT_NE(out.find("triangles 2"), std::string::npos) << out;
  // A real pattern still expands, numbered from 1 here.
  for (int i = 1; i <= 3; ++i) write_quad_obj(dir + "/seq_0" + std::to_string(i) + ".obj");
  ASSERT_EQ(run_command(kBin + " info --scene '" + dir + "/seq_%02d.obj'", &out), 0) << out;
  EXPECT_NE(out.find("frames 3"), std::string::npos) << out;
  // A catalog path goes through the same code.
  write_text(dir + "/catalog.json", "{\"scenes\": {\"p\": {\"path\": \"" + dir + "/x%n%n.obj\"}}}");
  EXPECT_EQ(run_command("timeout 30 " + kBin + " info --catalog " + dir + "/catalog.json -scn p", &out), 1) << out;
  EXPECT_NE(out.find("x%n%n.obj: no such file or directory"), std::string::npos) << out;
}

TEST(FramePatterns, FramePathsGlobCharactersAndNumericOrder) {
  const std::string dir = temp_dir("hostile_glob_order");
  write_quad_obj(dir + "/a[1].obj");
  std::string out;
  ASSERT_EQ(run_command(kBin + " info --scene '" + dir + "/a[1].obj'", &out), 0) << out;
  // frame_2 before frame_10: frame f has its quad moved to x = f.
  fs::create_directories(dir + "/seq");
  for (int f : {0, 1, 2, 10})
    write_text(dir + "/seq/frame_" + std::to_string(f) + ".obj",
               "v " + std::to_string(f) + " 0 0\nv " + std::to_string(f + 1) + " 0 0\nv " + std::to_string(f) + " 1 0\nf 1 2 3\n");
  for (const std::string& spec : {dir + "/seq", dir + "/seq/frame_*.obj"}) {
    const Scene s = load_scene_path(spec);
    ASSERT_EQ(s.frame_count(), 4u);
    const float expect_x[4] = {0, 1, 2, 10};
    for (std::size_t f = 0; f < 4; ++f) EXPECT_EQ(FrameData(s, f).view().positions[0].x, expect_x[f]) << spec << " frame " << f;
  }
}

// ---------------------------------------------------------------- OBJ faces

TEST(ObjPolygons, MoreThan255CornersAreFannedNotCorrupted) {
  const std::string dir = temp_dir("hostile_polygon");
  for (const std::size_t n : {std::size_t{256}, std::size_t{300}, std::size_t{500}, std::size_t{1000}}) {
    std::string text;
    for (std::size_t i = 0; i < n; ++i) {
      const double a = 2 * std::numbers::pi * static_cast<double>(i) / static_cast<double>(n);
      text += "v " + std::to_string(std::cos(a)) + " " + std::to_string(std::sin(a)) + " 0\n";
    }
    text += "v 0 0 1\nf";
    for (std::size_t i = 1; i <= n; ++i) text += " " + std::to_string(i);
    text += "\nf 1 2 " + std::to_string(n + 1) + "\n";
    const std::string path = dir + "/p" + std::to_string(n) + ".obj";
    write_text(path, text);
    const Scene s = load_scene_path(path);
    ASSERT_EQ(s.triangle_count(), n - 2 + 1) << n;
    for (std::size_t k = 1; k + 1 < n; ++k) {  // the fan (0, k, k+1), as for every polygon
      EXPECT_EQ(s.indices[3 * (k - 1)], 0u);
      EXPECT_EQ(s.indices[3 * (k - 1) + 1], k);
      EXPECT_EQ(s.indices[3 * (k - 1) + 2], k + 1);
    }
    const std::size_t last = n - 2;  // the triangle after the big face is not lost
    EXPECT_EQ(s.indices[3 * last], 0u);
    EXPECT_EQ(s.indices[3 * last + 1], 1u);
    EXPECT_EQ(s.indices[3 * last + 2], n);
  }
}

TEST(ObjPolygons, LoneCarriageReturnsEndLinesAsInTinyobjloader) {
  const std::string dir = temp_dir("hostile_cr");
  write_text(dir + "/cr.obj", "v 0 0 0\rv 1 0 0\rv 0 1 0\rf 1 2 3\r");
  EXPECT_EQ(load_scene_path(dir + "/cr.obj").triangle_count(), 1u);
  write_text(dir + "/crinf.obj", "v 0 0 0\rv 1e39 0 0\rv 0 1 0\rf 1 2 3\r");
  expect_error([&] { load_scene_path(dir + "/crinf.obj"); }, {"crinf.obj:2:", "'1e39' is not finite"});
  write_text(dir + "/crlf.obj", "v 0 0 0\r\nv 1 0 0\r\nv 0 1 0\r\nf 1 2 x\r\n");
  expect_error([&] { load_scene_path(dir + "/crlf.obj"); }, {"crlf.obj:4:"});
}

TEST(ObjPolygons, ObjCornersAndNormalIndicesAreChecked) {
  const std::string dir = temp_dir("hostile_obj_corners");
  const std::pair<const char*, const char*> cases[] = {
      {"f 1/ 2/ 3/", "corner '1/' is not v, v/vt, v/vt/vn or v//vn"},
      {"f 1// 2// 3//", "corner '1//' is not v"},
      {"f 1/1/1/1 2 3", "corner '1/1/1/1' is not v"},
      {"f 1//x 2//1 3//1", "normal index 'x' is not a whole number"},
      {"f 1//99999999999999999999 2//1 3//1", "normal index 99999999999999999999 is out of range"},
      {"f 1//2 2//1 3//1", "face refers to normal 2 but the file defines only 1"},
      {"f 1//-2 2//1 3//1", "relative normal index -2 reaches before the first one"},
  };
  for (const auto& [face, message] : cases) {
    write_text(dir + "/t.obj", std::string("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\n") + face + "\n");
    expect_error([&] { load_scene_path(dir + "/t.obj"); }, {"t.obj:5:", message});
  }
  write_text(dir + "/ok.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\nf 1/1/1 2//1 3/1\n");
  EXPECT_EQ(load_scene_path(dir + "/ok.obj").triangle_count(), 1u);
}

// ---------------------------------------------------------------- PLY properties

TEST(PlyProperties, PlyListsWhereNumbersBelong) {
  const std::string dir = temp_dir("hostile_ply_lists");
  write_text(dir + "/x.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty list uchar float x\nproperty float y\nproperty float z\n"
                             "element face 1\nproperty list uchar int vertex_indices\nend_header\n1 5 0 0\n1 6 1 0\n1 7 0 1\n3 0 1 2\n");
  expect_error([&] { load_scene_path(dir + "/x.ply"); }, {"x.ply:3:", "vertex property 'x' is a list"});
  std::string bin = "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                    "element face 1\nproperty list float float vertex_indices\nend_header\n";
  const float v[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  const float face[4] = {3.7f, 0.5f, 1.9f, 2.99f};
  bin.append(reinterpret_cast<const char*>(v), sizeof v);
  bin.append(reinterpret_cast<const char*>(face), sizeof face);
  write_text(dir + "/f.ply", bin);
  expect_error([&] { load_scene_path(dir + "/f.ply"); }, {"f.ply", "list length 3.7 is not a whole number"});
}

TEST(PlyProperties, ANanInAPropertyThatIsNotAPositionIsNotRead) {
  const std::string dir = temp_dir("hostile_ply_nan");
  // A NaN in a vertex property that is not a position is not read, so not an error.
  write_text(dir + "/n.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                             "property float nx\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                             "0 0 0 nan\n1 0 0 0\n0 1 0 0\n3 0 1 2\n");
  EXPECT_EQ(load_scene_path(dir + "/n.ply").triangle_count(), 1u);
}

// ---------------------------------------------------------------- catalog and bench JSON

TEST(JsonInputs, CatalogAndBenchTypeErrorsNameTheKey) {
  const std::string dir = temp_dir("hostile_json_types");
  const std::pair<const char*, const char*> catalogs[] = {
      {R"({"scenes":{"t":{"generator":"random","camera":{"eye":[0,0,5],"look_at":[0,0,0],"fov":"x"}}}})", "scenes.t.camera.fov: expected a number"},
      {R"({"scenes":{"t":{"generator":"random","camera":{"look_at":[0,0,0]}}}})", "scenes.t.camera: missing key 'eye'"},
      {R"({"scenes":{"t":{"generator":"random","description":5}}})", "scenes.t.description: expected a string"},
      {R"({"scenes":{"t":{"generator":"random","light":{"position":[0,1,0],"intensity":"x"}}}})", "scenes.t.light.intensity: expected a number"},
      {R"({"scenes":{"t":{"generator":"random","sky":[1e300,0,0]}}})", "scenes.t.sky: 1e+300 is beyond the float range"},
  };
  for (const auto& [json, message] : catalogs) {
    write_text(dir + "/c.json", json);
    std::string out;
    EXPECT_EQ(run_command(kBin + " info --catalog " + dir + "/c.json -scn t", &out), 1) << json << out;
    EXPECT_NE(out.find(message), std::string::npos) << json << ": " << out;
    EXPECT_EQ(out.find("json.exception"), std::string::npos) << out;
  }
  const std::string good = read_text(std::string(ATRACER_SOURCE_DIR) + "/fuzz/corpus/report/small-bench.json");
  ASSERT_FALSE(good.empty());
  const std::pair<std::pair<std::string, std::string>, const char*> benches[] = {
      {{"\"threads\":1,", "\"threads\":1e300,"}, "measurements[0].threads: expected a whole number in [1, 1024], got 1e+300"},
      {{"\"threads\":1,", "\"threads\":-1,"}, "measurements[0].threads: expected a whole number"},
      {{"\"resolution\":", "\"resolution\":1e300,\"x\":"}, "settings.resolution: expected a whole number"},
  };
  for (const auto& [swap, message] : benches) {
    std::string text = good;
    const auto at = text.find(swap.first);
    ASSERT_NE(at, std::string::npos) << swap.first;
    text.replace(at, swap.first.size(), swap.second);
    write_text(dir + "/b.json", text);
    std::string out;
    EXPECT_EQ(run_command(kBin + " report " + dir + "/b.json -o " + dir + "/b.html", &out), 1) << out;
    EXPECT_NE(out.find(message), std::string::npos) << out;
  }
  // The untouched seed makes a report.
  write_text(dir + "/ok.json", good);
  std::string out;
  EXPECT_EQ(run_command(kBin + " report " + dir + "/ok.json -o " + dir + "/ok.html", &out), 0) << out;
}

// ---------------------------------------------------------------- textures

TEST(Textures, PnmTexturesAreRescaledByTheirMaxval) {
  const std::string dir = temp_dir("hostile_pnm");
  const std::pair<std::string, std::string> images[] = {
      {"P6\n1 1\n15\n", std::string(3, '\x0f')},                  // white at maxval 15
      {"P6\n1 1\n1\n", std::string(3, '\x01')},                    // white at maxval 1
      {"P6\n1 1\n1000\n", std::string("\x03\xe8\x03\xe8\x03\xe8", 6)},  // white at maxval 1000 (16-bit)
      {"P5\n1 1\n256\n", std::string("\x01\x00", 2)},              // white at maxval 256 (grey)
  };
  for (const auto& [header, pixels] : images) {
    write_text(dir + "/t.ppm", header + pixels);
    int w = 0, h = 0;
    const std::vector<unsigned char> rgb = decode_image_rgb8(dir + "/t.ppm", w, h);
    ASSERT_EQ(rgb.size(), 3u) << header;
    EXPECT_EQ(rgb[0], 255) << header;
    EXPECT_EQ(rgb[2], 255) << header;
  }
  write_text(dir + "/z.ppm", std::string("P6\n1 1\n0\n") + std::string(3, '\0'));
  int w = 0, h = 0;
  expect_error([&] { decode_image_rgb8(dir + "/z.ppm", w, h); }, {"z.ppm", "maxval 0 is outside [1, 65535]"});
}

TEST(Textures, TextureCoordinatesNearTheFloatLimitSampleSafely) {
  const Texture t(2, 2, {0, 0, 0, 255, 255, 255, 255, 0, 0, 0, 255, 0});
  const float huge = 3e38f, inf = std::numeric_limits<float>::infinity();
  for (const Vec2 uv : {Vec2{huge, -huge}, Vec2{-huge, huge}, Vec2{inf, 0.5f}, Vec2{0.5f, -inf}, Vec2{std::nanf(""), 0.25f}}) {
    const Vec3 c = t.sample(uv);  // UBSan: no float-to-integer overflow
    EXPECT_TRUE(is_finite(c));
  }
  // Wrapping is unchanged for ordinary coordinates.
  EXPECT_EQ(t.sample({0.25f, 0.75f}).x, t.sample({1.25f, -0.25f}).x);
}

// ---------------------------------------------------------------- devices and FIFOs as inputs, interrupted loads

TEST(Devices, DevicesAndFifosAreRefusedAsInputsAtOnce) {
  const std::string dir = temp_dir("hostile_devices");
  fs::create_symlink("/dev/zero", dir + "/zero.obj");
  fs::create_symlink("/dev/urandom", dir + "/random.ply");
  fs::create_symlink("/dev/zero", dir + "/zero.aff");
  ASSERT_EQ(::mkfifo((dir + "/fifo.obj").c_str(), 0644), 0);
  ASSERT_EQ(::mkfifo((dir + "/fifo.rays").c_str(), 0644), 0);
  write_quad_obj(dir + "/quad.obj");
  // An AFF that includes a device, an OBJ whose mtllib is a FIFO, and a folder as an include.
  write_text(dir + "/inc.aff", "i 0 zero.aff\n");
  fs::create_directories(dir + "/folder.aff");
  write_text(dir + "/incdir.aff", "i 0 folder.aff\n");
  ASSERT_EQ(::mkfifo((dir + "/m.mtl").c_str(), 0644), 0);
  write_text(dir + "/mtl.obj", "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
  fs::create_directories(dir + "/x.ply");
  const std::pair<std::string, std::string> cases[] = {
      {"info --scene " + dir + "/zero.obj", dir + "/zero.obj: is a character device, not a scene file"},
      {"info --scene " + dir + "/random.ply", dir + "/random.ply: is a character device, not a PLY file"},
      {"info --scene " + dir + "/zero.aff", dir + "/zero.aff: is a character device, not an AFF file"},
      {"info --scene " + dir + "/fifo.obj", dir + "/fifo.obj: is a FIFO, not a scene file"},
      {"info --scene " + dir + "/inc.aff", "is a character device, not an AFF file"},
      {"info --scene " + dir + "/incdir.aff", "is a folder, not an AFF file"},
      {"info --scene " + dir + "/mtl.obj", dir + "/m.mtl: is a FIFO, not a material (MTL) file"},
      {"info --scene " + dir + "/x.ply", dir + "/x.ply: is a folder, not a PLY file"},
      {"query --scene " + dir + "/quad.obj --rays /dev/zero", "/dev/zero: is a character device, not a ray file"},
      {"query --scene " + dir + "/quad.obj --rays " + dir + "/fifo.rays", "fifo.rays: is a FIFO, not a ray file"},
      {"query --scene " + dir + "/quad.obj --rays " + dir, dir + ": is a folder, not a ray file"},
      {"info --catalog /dev/zero", "/dev/zero: is a character device, not a catalog file"},
  };
  for (const auto& [args, message] : cases) {
    std::string out;
    // timeout: a FIFO used to block for ever, a device to read until memory ran out.
    EXPECT_EQ(run_command("timeout 30 " + kBin + " " + args, &out), 1) << args << ": " << out;
    EXPECT_NE(out.find(message), std::string::npos) << args << ": " << out;
  }
  expect_error([] { read_input_file("/dev/null", "ray file"); }, {"/dev/null: is a character device"});
}

TEST(Devices, ALongLoadStopsWhenInterrupted) {
  const std::string dir = temp_dir("hostile_interrupt");
  write_quad_obj(dir + "/quad.obj");
  std::atomic<bool> stop{true};
  set_interrupt_flag(&stop);
  expect_error([&] { load_scene_path(dir + "/quad.obj"); }, {"quad.obj", "interrupted"});
  try {
    load_scene_path(dir + "/quad.obj");
  } catch (const Interrupted&) {
    SUCCEED();
  } catch (...) {
    ADD_FAILURE() << "not an Interrupted";
  }
  stop = false;
  EXPECT_EQ(load_scene_path(dir + "/quad.obj").triangle_count(), 2u);
  set_interrupt_flag(nullptr);
}

TEST(Devices, SigtermDuringALoadExits130) {
  const std::string dir = temp_dir("hostile_sigterm");
  // About 60 MB of OBJ: seconds to load, so the signal lands inside the load.
  {
    std::ofstream f(dir + "/big.obj");
    const std::size_t n = sanitized_scale(1500000, 5);
    for (std::size_t i = 0; i < n; ++i) f << "v " << i % 1000 << " " << i / 1000 << " " << (i * 7) % 13 << "\n";
    for (std::size_t i = 1; i + 2 <= n; ++i) f << "f " << i << " " << i + 1 << " " << i + 2 << "\n";
    // A relative index: the file is read by tinyobjloader, after the fast
    // path has read it to its end, as slow as before (the fast path, at
    // 200+ MB/s, would be done before the signal; obj_fast_test stops it).
    f << "f -3 -2 -1\n";
  }
  std::string out;
  // 1 s: well after the handler is installed (start-up under a loaded CI machine), well before the load ends.
  // One SIGTERM to atracer itself (timeout would also signal its process group: a second
  // signal ends the process at once, by design).
  const int code = run_command("(" + kBin + " info --scene " + dir + "/big.obj 2>&1 & pid=$!; sleep 1; kill -TERM $pid; wait $pid; echo rc=$?)", &out);
  EXPECT_EQ(code, 0);
  EXPECT_NE(out.find("rc=130"), std::string::npos) << "not stopped by SIGTERM in the load: " << out;
  EXPECT_NE(out.find("big.obj: interrupted"), std::string::npos) << out;
}

// ---------------------------------------------------------------- memory checks

TEST(MemoryChecks, DecodedTexturesAreCheckedBeforeDecoding) {
  const std::string dir = temp_dir("hostile_texture");
  write_text(dir + "/huge.png", png_claiming(16000, 16000));
  write_text(dir + "/m.mtl", "newmtl big\nKd 1 1 1\nmap_Kd huge.png\n");
  write_text(dir + "/t.obj", "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nusemtl big\nf 1/1 2/2 3/3\n");
  std::string out;
  ASSERT_EQ(run_command("ATRACER_MEMORY_LIMIT=100M " + kBin + " info --scene " + dir + "/t.obj", &out), 0) << out;
  EXPECT_NE(out.find("huge.png: decoding this 16000x16000 image needs about"), std::string::npos) << out;
  EXPECT_NE(out.find("but only 100.0 MiB is available"), std::string::npos) << out;
  int w = 0, h = 0;
  ::setenv("ATRACER_MEMORY_LIMIT", "100M", 1);
  expect_error([&] { decode_image_rgb8(dir + "/huge.png", w, h); }, {"huge.png", "16000x16000"});
  ::unsetenv("ATRACER_MEMORY_LIMIT");
}

TEST(MemoryChecks, MarblesCountTheirFrames) {
  const std::string dir = temp_dir("hostile_marbles");
  // 100,000 marbles x 100,000 frames: the centres alone are 120 GB.
  write_text(dir + "/c.json",
             R"({"scenes": {"m": {"generator": "marbles", "params": {"marbles": 100000, "frames": 100000, "rings": 2}}}})");
  std::string out;
  EXPECT_EQ(run_command(kBin + " info --catalog " + dir + "/c.json -scn m", &out), 1) << out;
  EXPECT_NE(out.find("100000 marbles of 16 triangles over 100000 frames needs about 11"), std::string::npos) << out;
  // Under a limit, a scene whose mesh fits but whose frames do not.
  write_text(dir + "/d.json",
             R"({"scenes": {"m": {"generator": "marbles", "params": {"marbles": 2000, "frames": 50000, "rings": 2}}}})");
  EXPECT_EQ(run_command("ATRACER_MEMORY_LIMIT=1G " + kBin + " info --catalog " + dir + "/d.json -scn m", &out), 1) << out;
  EXPECT_NE(out.find("over 50000 frames needs about 1.1 GiB"), std::string::npos) << out;
}

TEST(MemoryChecks, AffCountsThatOverflowTheSizeAreErrorsWithFileAndLine) {
  const std::string dir = temp_dir("hostile_aff_count");
  write_text(dir + "/c.aff", "m\nvertices 3074457345618258603\n0 0 0\n");
  expect_error([&] { load_scene_path(dir + "/c.aff"); }, {"c.aff:2:", "3074457345618258603 is larger than the rest of the file"});
  write_text(dir + "/p.aff", "p 6148914691236517206\n0 0 0\n");
  expect_error([&] { load_scene_path(dir + "/p.aff"); }, {"p.aff:1:", "larger than the rest of the file"});
}

TEST(MemoryChecks, AffScenesAreCheckedAgainstTheMemoryLimit) {
  const std::string dir = temp_dir("hostile_aff_memory");
  std::string out;
  // AFF scenes are checked against the memory limit like the others.
  write_text(dir + "/t.aff", "p 3 0 0 0 1 0 0 0 1 0\n");
  EXPECT_EQ(run_command("ATRACER_MEMORY_LIMIT=100 " + kBin + " info --scene " + dir + "/t.aff", &out), 1) << out;
  EXPECT_NE(out.find("t.aff: a scene of 3 vertices and 1 triangles needs about"), std::string::npos) << out;
}

TEST(MemoryChecks, OutOfMemoryIsAMessageNotACrashOrABareBadAlloc) {
  if (kSanitized) GTEST_SKIP() << "sanitizers reserve terabytes of address space: ulimit -v cannot be set under them";
  const std::string dir = temp_dir("hostile_oom");
  write_text(dir + "/r.json", R"({"scenes":{"t":{"generator":"random","params":{"triangles":1500000}}}})");
  for (const char* s : {"embree", "bvh", "kdtree"}) {
    std::string out;
    // Embree used to crash (exit 139: its geometry buffer came back null); the others said only std::bad_alloc.
    EXPECT_EQ(run_command("ulimit -v 400000 && " + kBin + " info --catalog " + dir + "/r.json -scn t --structure " + s, &out), 1)
        << s << ": " << out;
    EXPECT_NE(out.find("out of memory"), std::string::npos) << s << ": " << out;
    EXPECT_NE(out.find("1500000 triangles"), std::string::npos) << s << ": " << out;
  }
}

}  // namespace
}  // namespace atracer::test
