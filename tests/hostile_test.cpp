// Hostile input and the file system (issue 14): one regression test for each
// bug found by independent testing. Everything is made in the tests' own
// temporary folders; nothing outside them is written.
#include <fcntl.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

#include "atracer/accel/accel.h"
#include "atracer/app/bench.h"
#include "atracer/app/stats_writer.h"
#include "atracer/render/image.h"
#include "atracer/scene/catalog.h"
#include "atracer/scene/obj_loader.h"
#include "atracer/scene/texture.h"
#include "atracer/util/file_io.h"
#include "atracer/util/memory.h"
#include "atracer/util/parallel.h"
#include "atracer/util/parse.h"
#include "test_util.h"

namespace fs = std::filesystem;

namespace atracer::test {
namespace {

/// Expects query's hit lines to match `reference` token for token; numbers may
/// differ by `rel` relative (Embree's AVX2 and AVX-512 kernels round t, u and v
/// differently: 0.99999994 where ours give 1), words must be equal.
void expect_hits_near(const std::string& text, const std::string& reference, double rel, const std::string& label) {
  std::istringstream a(text), b(reference);
  std::string x, y;
  while (true) {
    const bool more_a = static_cast<bool>(a >> x), more_b = static_cast<bool>(b >> y);
    ASSERT_EQ(more_a, more_b) << label << ": " << text << " vs " << reference;
    if (!more_a) return;
    char* ex = nullptr;
    char* ey = nullptr;
    const double dx = std::strtod(x.c_str(), &ex), dy = std::strtod(y.c_str(), &ey);
    if (*ex == 0 && *ey == 0 && ex != x.c_str() && ey != y.c_str())
      EXPECT_LE(std::abs(dx - dy), rel * std::max(1.0, std::abs(dy))) << label << ": " << x << " vs " << y;
    else
      EXPECT_EQ(x, y) << label;
  }
}

const std::string kBin = ATRACER_BINARY;

/// A small OBJ (two triangles) at path.
void write_quad_obj(const std::string& path) {
  write_text(path, "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n");
}

/// Text rays through the quad.
std::string quad_rays(const std::string& dir) {
  std::string p = dir + "/rays.txt";
  write_text(p, "0.25 0.25 1 0 0 -1\n0.75 0.75 1 0 0 -1\n5 5 1 0 0 -1\n");
  return p;
}

bool is_char_device(const std::string& p) {
  struct stat st{};
  return ::lstat(p.c_str(), &st) == 0 && S_ISCHR(st.st_mode);
}
bool is_fifo(const std::string& p) {
  struct stat st{};
  return ::lstat(p.c_str(), &st) == 0 && S_ISFIFO(st.st_mode);
}
bool is_symlink(const std::string& p) {
  struct stat st{};
  return ::lstat(p.c_str(), &st) == 0 && S_ISLNK(st.st_mode);
}

/// Names in dir (dot files too).
std::vector<std::string> listing(const std::string& dir) {
  std::vector<std::string> out;
  for (const auto& e : fs::directory_iterator(dir)) out.push_back(e.path().filename().string());
  std::sort(out.begin(), out.end());
  return out;
}

// ---------------------------------------------------------------- 1. atomic writes

TEST(AtomicWrite, HitsToACharacterDeviceWriteThroughItAndLeaveItADevice) {
  const std::string dir = temp_dir("hostile_null_device");
  write_quad_obj(dir + "/quad.obj");
  const std::string null_dev = dir + "/null";
  if (::mknod(null_dev.c_str(), S_IFCHR | 0666, makedev(1, 3)) != 0)
    GTEST_SKIP() << "cannot mknod a null device here (" << std::strerror(errno) << "; CI runs as root and can)";
  std::string out;
  ASSERT_EQ(run_command(kBin + " query --scene " + dir + "/quad.obj --rays " + quad_rays(dir) + " --hits " + null_dev, &out), 0) << out;
  EXPECT_TRUE(is_char_device(null_dev)) << "the device was replaced by a regular file";
  // The same for every other writer: stats, report, PNG frames through a symlink to the device.
  ASSERT_EQ(run_command(kBin + " --scene " + dir + "/quad.obj -res 8 8 -q -statsFile " + null_dev, &out), 0) << out;
  EXPECT_TRUE(is_char_device(null_dev));
  const std::string frames = dir + "/frames";
  fs::create_directories(frames);
  fs::create_symlink(null_dev, frames + "/frame_00000.png");
  ASSERT_EQ(run_command(kBin + " --scene " + dir + "/quad.obj -res 8 8 -q -save --out " + frames, &out), 0) << out;
  EXPECT_TRUE(is_symlink(frames + "/frame_00000.png"));
  EXPECT_TRUE(is_char_device(null_dev));
  EXPECT_EQ(listing(frames), std::vector<std::string>{"frame_00000.png"}) << "a temporary was left behind";
}

TEST(AtomicWrite, HitsToAFifoAreStreamedToItsReader) {
  const std::string dir = temp_dir("hostile_fifo");
  write_quad_obj(dir + "/quad.obj");
  const std::string fifo = dir + "/hits.fifo";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0644), 0);
  std::string out;
  // The reader runs in the background; timeout keeps a regression from hanging the suite.
  ASSERT_EQ(run_command("cat " + fifo + " > " + dir + "/received & timeout 60 " + kBin + " query --scene " + dir +
                            "/quad.obj --rays " + quad_rays(dir) + " --hits " + fifo + "; rc=$?; wait; exit $rc",
                        &out),
            0)
      << out;
  EXPECT_TRUE(is_fifo(fifo));
  const std::string received = read_text(dir + "/received");
  EXPECT_EQ(std::count(received.begin(), received.end(), '\n'), 3) << received;
  EXPECT_NE(received.find("miss"), std::string::npos) << received;
}

TEST(AtomicWrite, HitsToStdoutGoThroughThePipe) {
  const std::string dir = temp_dir("hostile_stdout");
  write_quad_obj(dir + "/quad.obj");
  std::string out;
  ASSERT_EQ(run_command(kBin + " query --scene " + dir + "/quad.obj --rays " + quad_rays(dir) + " --hits /dev/stdout | cat", &out), 0);
  EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 3) << out;
  EXPECT_TRUE(is_char_device("/dev/null"));
}

TEST(AtomicWrite, ASymlinkIsFollowedAndKept) {
  const std::string dir = temp_dir("hostile_symlink");
  write_quad_obj(dir + "/quad.obj");
  write_text(dir + "/real_hits.txt", "old\n");
  fs::create_symlink("real_hits.txt", dir + "/hits.txt");  // relative, as users make them
  std::string out;
  ASSERT_EQ(run_command(kBin + " query --scene " + dir + "/quad.obj --rays " + quad_rays(dir) + " --hits " + dir + "/hits.txt", &out), 0) << out;
  EXPECT_TRUE(is_symlink(dir + "/hits.txt")) << "the symlink was replaced";
  const std::string hits = read_text(dir + "/real_hits.txt");
  EXPECT_EQ(std::count(hits.begin(), hits.end(), '\n'), 3) << hits;
  // A dangling link: the file it names is created.
  fs::create_symlink("new_hits.txt", dir + "/dangling.txt");
  ASSERT_EQ(run_command(kBin + " query --scene " + dir + "/quad.obj --rays " + quad_rays(dir) + " --hits " + dir + "/dangling.txt", &out), 0) << out;
  EXPECT_TRUE(is_symlink(dir + "/dangling.txt"));
  EXPECT_FALSE(read_text(dir + "/new_hits.txt").empty());
}

TEST(AtomicWrite, APlantedTemporarySymlinkIsNeverWrittenThrough) {
  const std::string dir = temp_dir("hostile_planted");
  write_quad_obj(dir + "/quad.obj");
  const std::string victim = dir + "/victim.txt";  // stands for a file outside --out
  write_text(victim, "precious\n");
  const std::string frames = dir + "/frames";
  fs::create_directories(frames);
  // Every name the old code or an obvious new one could use.
  for (const char* name : {"frame_00000.png.tmp", ".frame_00000.png.tmp", "frame_00000.png~", "stats.csv.tmp"})
    fs::create_symlink(victim, frames + "/" + name);
  std::string out;
  ASSERT_EQ(run_command(kBin + " --scene " + dir + "/quad.obj -res 16 16 -q -save --out " + frames, &out), 0) << out;
  EXPECT_EQ(read_text(victim), "precious\n");
  const Image img = read_image(frames + "/frame_00000.png");
  EXPECT_EQ(img.width, 16u);
  // The library call itself, with a planted PATH.tmp.
  fs::create_symlink(victim, dir + "/out.txt.tmp");
  write_file_atomic(dir + "/out.txt", "new\n");
  EXPECT_EQ(read_text(dir + "/out.txt"), "new\n");
  EXPECT_EQ(read_text(victim), "precious\n");
  EXPECT_TRUE(is_symlink(dir + "/out.txt.tmp"));
}

TEST(AtomicWrite, ReplacingAFileKeepsItsPermissionsAndLeavesNoTemporary) {
  const std::string dir = temp_dir("hostile_perms");
  write_text(dir + "/f.txt", "old");
  ASSERT_EQ(::chmod((dir + "/f.txt").c_str(), 0640), 0);
  write_file_atomic(dir + "/f.txt", "new");
  struct stat st{};
  ASSERT_EQ(::stat((dir + "/f.txt").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0640u);
  EXPECT_EQ(read_text(dir + "/f.txt"), "new");
  EXPECT_EQ(listing(dir), std::vector<std::string>{"f.txt"});
  expect_error([&] { write_file_atomic(dir, "x"); }, {dir, "it is a folder"});
}

// A regression guard for the bug that started issue 14: a test wrote --hits /dev/null
// and atracer renamed a regular file over it. This runs every writer at /dev/null.
TEST(AtomicWrite, DevNullStaysACharacterDevice) {
  ASSERT_TRUE(is_char_device("/dev/null")) << "/dev/null was already replaced before this test";
  const std::string dir = temp_dir("hostile_dev_null");
  write_quad_obj(dir + "/quad.obj");
  std::string out;
  EXPECT_EQ(run_command(kBin + " query --scene " + dir + "/quad.obj --rays " + quad_rays(dir) + " --hits /dev/null", &out), 0) << out;
  EXPECT_EQ(run_command(kBin + " --scene " + dir + "/quad.obj -res 8 8 -q -statsFile /dev/null", &out), 0) << out;
  write_file_atomic("/dev/null", "data");
  EXPECT_TRUE(is_char_device("/dev/null"));
}

// ---------------------------------------------------------------- 2. format strings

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

// ---------------------------------------------------------------- 3. big OBJ polygons

TEST(ObjPolygons, MoreThan255CornersAreFannedNotCorrupted) {
  const std::string dir = temp_dir("hostile_polygon");
  for (const std::size_t n : {std::size_t{256}, std::size_t{300}, std::size_t{500}, std::size_t{1000}}) {
    std::string text;
    for (std::size_t i = 0; i < n; ++i) {
      const double a = 2 * 3.14159265358979 * static_cast<double>(i) / static_cast<double>(n);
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

// ---------------------------------------------------------------- 4. full disk

TEST(FullDisk, AFailedWriteIsAnErrorAndLeavesNoPartialFile) {
  const std::string dir = temp_dir("hostile_full_disk");
  write_quad_obj(dir + "/quad.obj");
  const std::string frames = dir + "/frames";
  std::string out;
  // ulimit -f 2: files stop at 2 KiB; a 128x128 path-traced PNG (noise compresses badly) is far larger.
  const int code = run_command("ulimit -f 2 && " + kBin + " -scn random --render path -res 128 128 -q -save --out " + frames +
                                   " -statsFile " + dir + "/stats.csv",
                               &out);
  EXPECT_EQ(code, 1) << out;
  EXPECT_NE(out.find(frames + "/frame_00000.png: write failed"), std::string::npos) << out;
  EXPECT_FALSE(fs::exists(frames + "/frame_00000.png")) << "a truncated PNG was renamed into place";
  EXPECT_TRUE(listing(frames).empty()) << "the partial temporary was left";
  EXPECT_FALSE(fs::exists(dir + "/stats.csv")) << "a stats row was written for a frame that was not";
  // A device that is always full.
  expect_error([] { write_file_atomic("/dev/full", "data"); }, {"/dev/full: write failed", "No space left on device"});
}

// ---------------------------------------------------------------- 5. degenerate cameras and rays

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

// ---------------------------------------------------------------- 6. infinite vertices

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

// ---------------------------------------------------------------- 8. devices and FIFOs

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

// ---------------------------------------------------------------- 9. memory checks

/// A valid PNG of w x h pixels made of one filled row of zlib-stored data: stb
/// reads its header (w x h) before decoding, which is all the check needs.
std::string png_claiming(std::uint32_t w, std::uint32_t h) {
  // Start from a real 1x1 PNG, then patch IHDR's size and CRC.
  const Image one(1, 1);
  const std::string dir = temp_dir("hostile_png_src");
  write_png(dir + "/one.png", one);
  std::string png = read_text(dir + "/one.png");
  auto put32 = [&](std::size_t at, std::uint32_t v) {
    for (int i = 0; i < 4; ++i) png[at + i] = static_cast<char>((v >> (24 - 8 * i)) & 0xff);
  };
  put32(16, w);
  put32(20, h);
  std::uint32_t crc = 0xffffffffu;  // CRC-32 of "IHDR" + 13 data bytes
  for (std::size_t i = 12; i < 12 + 17; ++i) {
    crc ^= static_cast<unsigned char>(png[i]);
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xedb88320u & (0u - (crc & 1u)));
  }
  put32(29, ~crc);
  return png;
}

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

// ---------------------------------------------------------------- 10. threads

TEST(Threads, ThreadsThatCannotBeStartedAreAClearError) {
  const std::string dir = temp_dir("hostile_threads");
  write_quad_obj(dir + "/quad.obj");
  std::string out;
  // A process limit of 20 (ulimit -u counts threads) and 200 render threads. Root
  // ignores the limit, so as root (CI) the run drops to user nobody first.
  const std::string as_user = ::geteuid() == 0 ? "setpriv --reuid=65534 --regid=65534 --clear-groups " : "";
  if (!as_user.empty() && run_command(as_user + "test -x " + kBin + " -a -r " + dir + "/quad.obj") != 0) {
    // The checkout is not readable by nobody: the address-space limit then plays the same part.
    if (kSanitized) GTEST_SKIP() << "nobody cannot run " << kBin << ", and ulimit -v cannot be set under a sanitizer";
    const int code = run_command("ulimit -v 3000000 && " + kBin + " --scene " + dir + "/quad.obj -res 1024 1024 --render ao -th 1024 -q", &out);
    EXPECT_EQ(code, 1) << out;
    EXPECT_NE(out.find("cannot start 1024 threads (started "), std::string::npos) << out;
    return;
  }
  // Heavy tiles (AO at 1024x1024): the first threads must not finish every tile and exit
  // (freeing their slots) before the main thread has tried to start the rest.
  const int code = run_command(as_user + "bash -c 'ulimit -u 20 && " + kBin + " --scene " + dir +
                                   "/quad.obj -res 1024 1024 --render ao -th 200 -q'",
                               &out);
  EXPECT_EQ(code, 1) << out;
  EXPECT_NE(out.find("cannot start 200 threads (started "), std::string::npos) << out;
  EXPECT_EQ(out.find("terminate called"), std::string::npos) << out;
}

// ---------------------------------------------------------------- 11. stats CSV

/// RFC 4180 records of a CSV text.
std::vector<std::vector<std::string>> parse_csv(const std::string& text) {
  std::vector<std::vector<std::string>> rows(1);
  std::string field;
  bool quoted = false, row_started = false;
  for (std::size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    row_started = true;
    if (quoted) {
      if (c == '"' && i + 1 < text.size() && text[i + 1] == '"') { field += '"'; ++i; }
      else if (c == '"') quoted = false;
      else field += c;
    } else if (c == '"') {
      quoted = true;
    } else if (c == ',') {
      rows.back().push_back(field);
      field.clear();
    } else if (c == '\n') {
      rows.back().push_back(field);
      field.clear();
      rows.emplace_back();
      row_started = false;
    } else {
      field += c;
    }
  }
  if (row_started) rows.back().push_back(field);
  if (rows.back().empty()) rows.pop_back();
  return rows;
}

TEST(StatsCsv, LongAndOddScenePathsAreQuotedWholeRows) {
  const std::string dir = temp_dir("hostile_csv");
  const std::string odd = dir + "/a,b\n\"c\".obj";
  write_quad_obj(odd);
  const std::string long_dir = dir + "/" + std::string(200, 'd') + "/" + std::string(200, 'e') + "/" + std::string(200, 'f') +
                               "/" + std::string(200, 'g') + "/" + std::string(200, 'h') + "/" + std::string(200, 'i');
  fs::create_directories(long_dir);
  write_quad_obj(long_dir + "/quad.obj");
  for (const std::string& scene : {odd, long_dir + "/quad.obj"}) {
    const std::string stats = dir + "/stats.csv";
    std::string out;
    // The scene path is passed through a file so the shell never sees the newline.
    write_text(dir + "/args", scene);
    ASSERT_EQ(run_command(kBin + " --scene \"$(cat " + dir + "/args)\" --animate explode:3 -res 8 8 -q -statsFile " + stats, &out), 0)
        << out;
    const auto rows = parse_csv(read_text(stats));
    ASSERT_EQ(rows.size(), 4u) << read_text(stats);
    for (const auto& r : rows) ASSERT_EQ(r.size(), 20u) << read_text(stats);
    for (std::size_t f = 1; f < rows.size(); ++f) {
      EXPECT_EQ(rows[f][0], std::to_string(f - 1));
      EXPECT_EQ(rows[f][14], scene + " (explode)");
    }
  }
  // JSON Lines escape the structure name (quotes and control characters): the line parses back to it.
  StatsWriter w(dir + "/s.jsonl", "odd\"name\n", "a,b\n\"c\"", 1, 8, 8);
  w.write(FrameStats{});
  const std::string line = read_text(dir + "/s.jsonl");
  ASSERT_EQ(std::count(line.begin(), line.end(), '\n'), 1) << line;
  const nlohmann::json row = nlohmann::json::parse(line);
  EXPECT_EQ(row.at("structure"), "odd\"name\n");
  EXPECT_EQ(row.at("scene"), "a,b\n\"c\"");
}

// ---------------------------------------------------------------- 12. stdout

TEST(Stdout, FailedWritesToStdoutAreErrors) {
  const std::string dir = temp_dir("hostile_stdout_full");
  write_quad_obj(dir + "/quad.obj");
  const std::string cases[] = {
      "query --scene " + dir + "/quad.obj --rays " + quad_rays(dir),
      "info --scene " + dir + "/quad.obj",
      "--list-scenes",
      "--list-structures",
      "--help",
  };
  for (const std::string& args : cases) {
    std::string out;
    // In a subshell, so that only stdout is redirected (run_command sends stderr to its pipe).
    EXPECT_EQ(run_command("(" + kBin + " " + args + " > /dev/full)", &out), 1) << args << ": " << out;
    EXPECT_NE(out.find("cannot write to standard output"), std::string::npos) << args << ": " << out;
    EXPECT_EQ(run_command("(" + kBin + " " + args + " >&-)", &out), 1) << args << " (stdout closed): " << out;
    EXPECT_NE(out.find("cannot write to standard output"), std::string::npos) << args << ": " << out;
  }
}

// ---------------------------------------------------------------- 13. one number parser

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

// ---------------------------------------------------------------- 14. smaller ones

TEST(Smaller, EchoedTokensAreCapped) {
  const std::string dir = temp_dir("hostile_echo");
  write_text(dir + "/secret.txt", "root:" + std::string(300, 'x') + ":0:0:root:/root:/bin/bash\n");
  write_text(dir + "/inc.aff", "i 0 secret.txt\n");
  std::string out;
  EXPECT_EQ(run_command(kBin + " info --scene " + dir + "/inc.aff", &out), 1) << out;
  EXPECT_NE(out.find("secret.txt:1: unknown keyword 'root:xxx"), std::string::npos) << out;
  EXPECT_EQ(out.find("/bin/bash"), std::string::npos) << "the whole line was echoed: " << out;
  EXPECT_LT(out.size(), 400u) << out;
}

TEST(Smaller, CommandLineFormsAndEmptyPaths) {
  const std::string dir = temp_dir("hostile_cli");
  write_quad_obj(dir + "/quad.obj");
  std::string out;
  ASSERT_EQ(run_command(kBin + " --scene " + dir + "/quad.obj --res 24x16 -q -save --out " + dir + "/o", &out), 0) << out;
  const Image img = read_image(dir + "/o/frame_00000.png");
  EXPECT_EQ(img.width, 24u);
  EXPECT_EQ(img.height, 16u);
  ASSERT_EQ(run_command(kBin + " --scene " + dir + "/quad.obj -res 20x12 -q -save --out " + dir + "/o", &out), 0) << out;
  EXPECT_EQ(read_image(dir + "/o/frame_00000.png").width, 20u);
  const std::pair<const char*, const char*> cases[] = {
      {"--scene ''", "--scene: the path is empty"},
      {"-statsFile ''", "-statsFile: the path is empty"},
      {"--out ''", "--out: the path is empty"},
      {"-scn ''", "-scn: the scene name is empty"},
      {"--res 24y16", "expected a whole number"},
  };
  for (const auto& [args, message] : cases) {
    EXPECT_EQ(run_command(kBin + " " + args + " -q", &out), 2) << args << ": " << out;
    EXPECT_NE(out.find(message), std::string::npos) << args << ": " << out;
  }
}

TEST(Smaller, TextureCoordinatesNearTheFloatLimitSampleSafely) {
  const Texture t(2, 2, {0, 0, 0, 255, 255, 255, 255, 0, 0, 0, 255, 0});
  const float huge = 3e38f, inf = std::numeric_limits<float>::infinity();
  for (const Vec2 uv : {Vec2{huge, -huge}, Vec2{-huge, huge}, Vec2{inf, 0.5f}, Vec2{0.5f, -inf}, Vec2{std::nanf(""), 0.25f}}) {
    const Vec3 c = t.sample(uv);  // UBSan: no float-to-integer overflow
    EXPECT_TRUE(is_finite(c));
  }
  // Wrapping is unchanged for ordinary coordinates.
  EXPECT_EQ(t.sample({0.25f, 0.75f}).x, t.sample({1.25f, -0.25f}).x);
}


// ---------------------------------------------------------------- found by a second, independent round

TEST(SecondRound, OutOfMemoryIsAMessageNotACrashOrABareBadAlloc) {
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

TEST(SecondRound, AFifoOutputWithoutAReaderStopsAtOneSigterm) {
  const std::string dir = temp_dir("hostile_fifo_no_reader");
  ASSERT_EQ(::mkfifo((dir + "/frame_00000.png").c_str(), 0644), 0);
  std::string out;
  ASSERT_EQ(run_command("(" + kBin + " -scn random -res 4 4 -q -save --out " + dir +
                            " 2>&1 & pid=$!; sleep 1; kill -TERM $pid; wait $pid; echo rc=$?)",
                        &out),
            0);
  EXPECT_NE(out.find("rc=130"), std::string::npos) << "blocked in the FIFO's open: " << out;
  EXPECT_NE(out.find("frame_00000.png: interrupted"), std::string::npos) << out;
  EXPECT_TRUE(is_fifo(dir + "/frame_00000.png"));
}

TEST(SecondRound, AFullDiskLeavesTheStatsFileAtItsLastWholeRow) {
  const std::string dir = temp_dir("hostile_stats_full");
  std::string out;
  EXPECT_EQ(run_command("ulimit -f 2 && " + kBin + " -scn marbles -res 4 4 --frames 0:40 -q -statsFile " + dir + "/s.csv", &out), 1)
      << out;
  EXPECT_NE(out.find("s.csv: write to the stats file failed"), std::string::npos) << out;
  const std::string csv = read_text(dir + "/s.csv");
  ASSERT_FALSE(csv.empty());
  EXPECT_EQ(csv.back(), '\n') << "a partial row was left: ..." << csv.substr(csv.size() > 60 ? csv.size() - 60 : 0);
  for (const auto& row : parse_csv(csv)) EXPECT_EQ(row.size(), 20u);
}

TEST(SecondRound, NonFiniteVerticesFromAnyParserOrTransformAreErrors) {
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

TEST(SecondRound, EveryEchoedTokenIsCapped) {
  const std::string nines(300, '9'), xs(300, 'X');
  const std::string cases[] = {"--frames 0:" + nines, "-scn " + xs, "--structure " + xs, "--render " + xs,
                               "--animate " + xs, "--" + xs, xs, "bench --" + xs};
  for (const std::string& args : cases) {
    std::string out;
    EXPECT_NE(run_command(kBin + " " + args + " -q", &out), 0) << args.substr(0, 20);
    EXPECT_EQ(out.find(std::string(90, args.back())), std::string::npos) << "a token echoed in full: " << out;
    EXPECT_NE(out.find("..."), std::string::npos) << out;
  }
}

TEST(SecondRound, CatalogAndBenchTypeErrorsNameTheKey) {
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

TEST(SecondRound, SmallerOnes) {
  const std::string dir = temp_dir("hostile_second_small");
  write_quad_obj(dir + "/quad.obj");
  std::string out;
  // AFF scenes are checked against the memory limit like the others.
  write_text(dir + "/t.aff", "p 3 0 0 0 1 0 0 0 1 0\n");
  EXPECT_EQ(run_command("ATRACER_MEMORY_LIMIT=100 " + kBin + " info --scene " + dir + "/t.aff", &out), 1) << out;
  EXPECT_NE(out.find("t.aff: a scene of 3 vertices and 1 triangles needs about"), std::string::npos) << out;
  // bench --help is help, on stdout, exit 0.
  EXPECT_EQ(run_command(kBin + " bench --help 2>/dev/null", &out), 0);
  EXPECT_NE(out.find("usage: atracer bench"), std::string::npos) << out;
  // --hits - is stdout, not a file named '-'.
  ASSERT_EQ(run_command("cd " + dir + " && " + kBin + " query --scene quad.obj --rays " + quad_rays(dir) + " --hits -", &out), 0) << out;
  EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 3) << out;
  EXPECT_FALSE(fs::exists(dir + "/-"));
  // A screenshot without a file name fails before any window opens.
  EXPECT_EQ(run_command("env -u DISPLAY " + kBin + " view -scn random --view-script 'screenshot'", &out), 1) << out;
  EXPECT_NE(out.find("'screenshot' needs a file name"), std::string::npos) << out;
  // A NaN in a vertex property that is not a position is not read, so not an error.
  write_text(dir + "/n.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                             "property float nx\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                             "0 0 0 nan\n1 0 0 0\n0 1 0 0\n3 0 1 2\n");
  EXPECT_EQ(load_scene_path(dir + "/n.ply").triangle_count(), 1u);
  expect_error([] { parse_byte_count("18446744073709551616", "L"); }, {"more bytes than 64 bits can count"});
}


// ---------------------------------------------------------------- a third round

TEST(ThirdRound, ReportChartsEscapeNamesFromTheJson) {
  const std::string dir = temp_dir("hostile_xss");
  std::string text = read_text(std::string(ATRACER_SOURCE_DIR) + "/fuzz/corpus/report/small-bench.json");
  ASSERT_FALSE(text.empty());
  const std::string evil = "<script>alert(1)</script><img src=x onerror=alert(2)>&";
  for (const char* const quoted : {"\"bvh\"", "\"wooddoll\""}) {
    const std::string name = quoted;
    for (std::size_t at; (at = text.find(name)) != std::string::npos;) text.replace(at, name.size(), "\"" + evil + name.substr(1, name.size() - 2) + "\"");
  }
  write_text(dir + "/x.json", text);
  std::string out;
  ASSERT_EQ(run_command(kBin + " report " + dir + "/x.json -o " + dir + "/x.html", &out), 0) << out;
  const std::string html = read_text(dir + "/x.html");
  EXPECT_NE(html.find("&lt;script&gt;alert(1)"), std::string::npos);
  EXPECT_EQ(html.find("<script>alert"), std::string::npos) << "a name from the JSON went into the page raw";
  EXPECT_EQ(html.find("<img src=x"), std::string::npos);
}

TEST(ThirdRound, VerticesBeyondTheFloatArithmeticAreErrorsAndQueryNeedsNoCamera) {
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

TEST(ThirdRound, SubnormalDirectionsAndInfiniteTminAreUntraceableForAll) {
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

TEST(ThirdRound, AnOutputThatIsAnInputIsRefused) {
  const std::string dir = temp_dir("hostile_out_in");
  write_quad_obj(dir + "/quad.obj");
  const std::string rays = quad_rays(dir);
  write_text(dir + "/b.json", read_text(std::string(ATRACER_SOURCE_DIR) + "/fuzz/corpus/report/small-bench.json"));
  const std::pair<std::string, std::string> cases[] = {
      {"report " + dir + "/b.json -o " + dir + "/b.json", "is the input"},
      {"--scene " + dir + "/quad.obj -q -statsFile " + dir + "/quad.obj", "is the --scene input"},
      {"query --scene " + dir + "/quad.obj --rays " + rays + " --hits " + rays, "is the --rays input"},
      {"query --scene " + dir + "/quad.obj --rays " + rays + " --hits " + dir + "/quad.obj", "is the --scene input"},
      {"--scene " + dir + "/quad.obj -q -save --out " + dir + "/o -statsFile " + dir + "/o/frame_00000.png", "is a frame file"},
  };
  for (const auto& [args, message] : cases) {
    std::string out;
    EXPECT_EQ(run_command(kBin + " " + args, &out), 2) << args << ": " << out;
    EXPECT_NE(out.find(message), std::string::npos) << args << ": " << out;
  }
  EXPECT_EQ(read_text(dir + "/quad.obj").substr(0, 7), "v 0 0 0");
  EXPECT_NE(read_text(dir + "/b.json").find("atracer-bench/1"), std::string::npos);
}

TEST(ThirdRound, MaterialsAndLightsOutOfRangeNeverGiveNanPixels) {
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

TEST(ThirdRound, PlyListsWhereNumbersBelong) {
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

TEST(ThirdRound, FramePathsGlobCharactersAndNumericOrder) {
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

TEST(ThirdRound, ObjCornersAndNormalIndicesAreChecked) {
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

TEST(ThirdRound, TextReachingATerminalOrJsonIsClean) {
  const std::string dir = temp_dir("hostile_terminal");
  std::string out;
  // The path holds real ESC and BEL bytes; it goes through a file so the shell (dash) passes it as it is.
  write_text(dir + "/esc_args", dir + "/\x1b]0;pwned\x07\x1b[31mred.obj");
  EXPECT_EQ(run_command(kBin + " info --scene \"$(cat " + dir + "/esc_args)\"", &out), 1) << out;
  EXPECT_EQ(out.find('\x1b'), std::string::npos) << "an escape sequence reached the terminal";
  EXPECT_NE(out.find("red.obj"), std::string::npos) << out;
  // A Latin-1 file name in JSON Lines stats: U+FFFD, so the line stays valid UTF-8 JSON.
  const std::string latin1 = dir + "/caf\xe9.obj";
  write_quad_obj(latin1);
  write_text(dir + "/args", latin1);
  ASSERT_EQ(run_command(kBin + " --scene \"$(cat " + dir + "/args)\" -res 4 4 -q -statsFile " + dir + "/s.jsonl", &out), 0) << out;
  const std::string line = read_text(dir + "/s.jsonl");
  EXPECT_NE(line.find("caf\\ufffd.obj"), std::string::npos) << line;
  EXPECT_EQ(line.find('\xe9'), std::string::npos);
  EXPECT_EQ(nlohmann::json::parse(line).at("scene").get<std::string>().substr(latin1.size() - 8), "caf\xef\xbf\xbd.obj");
}

TEST(ThirdRound, FlagsThatDoNothingInTheCommandAreUsageErrors) {
  const std::string dir = temp_dir("hostile_flags");
  write_quad_obj(dir + "/quad.obj");
  const std::string rays = quad_rays(dir);
  const std::pair<std::string, std::string> cases[] = {
      {"--scene " + dir + "/quad.obj --view-script 'wait 3' -q", "drives the viewer"},
      {"query --scene " + dir + "/quad.obj --rays " + rays + " -save", "query: -save does not apply"},
      {"query --scene " + dir + "/quad.obj --rays " + rays + " --render ao", "query: --render does not apply"},
      {"query --scene " + dir + "/quad.obj --rays " + rays + " -statsFile " + dir + "/s.csv", "query: -statsFile does not apply"},
      {"--scene " + dir + "/quad.obj --rays " + rays + " -q", "--rays belongs to 'atracer query'"},
  };
  for (const auto& [args, message] : cases) {
    std::string out;
    EXPECT_EQ(run_command(kBin + " " + args, &out), 2) << args << ": " << out;
    EXPECT_NE(out.find(message), std::string::npos) << args << ": " << out;
  }
  std::string out;
  EXPECT_EQ(run_command("env -u DISPLAY " + kBin + " view -scn random --view-script 'quit now'", &out), 1) << out;
  EXPECT_NE(out.find("'quit' takes nothing"), std::string::npos) << out;
  EXPECT_EQ(run_command(kBin + " report --help", &out), 0) << out;
  EXPECT_NE(out.find("usage: atracer report"), std::string::npos) << out;
}


TEST(ThirdRound, PnmTexturesAreRescaledByTheirMaxval) {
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


TEST(ThirdRound, BenchRefusesNamesItDoesNotKnow) {
  const std::string dir = temp_dir("hostile_bench_names");
  const std::pair<std::string, std::string> cases[] = {
      {"bench --scenes nosuch --out " + dir, "--scenes: unknown scene 'nosuch'"},
      {"bench --structures nosuch --out " + dir, "--structures: unknown structure 'nosuch'"},
      {"bench --vs nosuch --out " + dir, "unknown structure 'nosuch'"},
  };
  for (const auto& [args, message] : cases) {
    std::string out;
    EXPECT_EQ(run_command(kBin + " " + args, &out), 2) << args << ": " << out;
    EXPECT_NE(out.find(message), std::string::npos) << out;
  }
  EXPECT_TRUE(listing(dir).empty()) << "an empty bench was written";
  // --quick keeps --scenes and --res given with it.
  const BenchOptions o = parse_bench_options({"--quick", "--scenes", "random", "--res", "16"});
  EXPECT_EQ(o.scenes, std::vector<std::string>{"random"});
  EXPECT_EQ(o.resolution, 16u);
  EXPECT_TRUE(o.quick);
}

}  // namespace
}  // namespace atracer::test
