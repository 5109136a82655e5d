// Bad input: every case gets an Error naming the file (and line where known)
// and what was wrong; none crashes.
#include <gtest/gtest.h>

#include <fstream>
#include <filesystem>
#include <functional>
#include <set>

#include "atracer/scene/catalog.h"
#include "atracer/scene/obj_loader.h"
#include "atracer/scene/texture.h"
#include "test_util.h"

namespace atracer::test {
namespace {


std::string obj(const std::string& name, const std::string& text) {
  std::string path = temp_dir("bad_" + name) + "/" + name + ".obj";
  write_text(path, text);
  return path;
}

/// One row of docs/bad-inputs.md's table of files.
struct BadInputRow {
  std::string file, exit, message;
};

std::vector<BadInputRow> documented_bad_inputs() {
  std::ifstream in(std::string(ATRACER_SOURCE_DIR) + "/docs/bad-inputs.md");
  std::vector<BadInputRow> rows;
  bool in_table = false;
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("| file | what is wrong | exit | atracer says |", 0) == 0) { in_table = true; continue; }
    if (!in_table || line.rfind("|---", 0) == 0) continue;
    if (line.rfind("| `", 0) != 0) { if (!rows.empty()) break; continue; }
    // | `file` | what | exit | `message` |
    std::vector<std::string> cells;
    std::size_t b = 1;
    for (std::size_t e; (e = line.find(" | ", b)) != std::string::npos; b = e + 3) cells.push_back(line.substr(b, e - b));
    cells.push_back(line.substr(b, line.size() - b - 2));
    auto unquote = [](std::string c) {
      while (!c.empty() && c.front() == ' ') c.erase(0, 1);
      return c.size() >= 2 && c.front() == '`' && c.back() == '`' ? c.substr(1, c.size() - 2) : c;
    };
    if (cells.size() != 4) { ADD_FAILURE() << "malformed row: " << line; continue; }
    rows.push_back({unquote(cells[0]), unquote(cells[2]), unquote(cells[3])});
  }
  return rows;
}

TEST(BadInputs, EveryFileInTheTableGetsItsDocumentedMessage) {
  const std::vector<BadInputRow> rows = documented_bad_inputs();
  ASSERT_GE(rows.size(), 30u) << "docs/bad-inputs.md lists at least 30 malformed files";
  const std::string dir = std::string(ATRACER_SOURCE_DIR) + "/tests/bad-inputs";
  std::set<std::string> listed;
  for (const BadInputRow& r : rows) {
    listed.insert(r.file);
    const std::string f = "tests/bad-inputs/" + r.file;
    std::string args = "info --scene " + f;
    if (r.file.ends_with(".json")) args = "info --catalog " + f + " -scn test";
    if (r.file.starts_with("report-")) args = "report " + f + " -o " + temp_dir("bad_input_report") + "/report.html";
    // Hits go to a file of the test's own: the suite writes nothing outside its temporary folders.
    const std::string hits = temp_dir("bad_input_table") + "/hits";
    if (r.file.ends_with(".rays")) args = "query -scn random --rays " + f + " --hits " + hits;
    if (r.file.ends_with(".raysbin")) args = "query -scn random --binary --rays " + f + " --hits " + hits;
    if (r.file.ends_with(".ats"))
      args = "query -scn random --structure-file " + f + " --rays tests/bad-inputs/helpers/one-ray.rays --hits " + hits;
    std::string out;
    const int code = run_command("cd " + std::string(ATRACER_SOURCE_DIR) + " && env -u ATRACER_SCENE_ROOT " +
                                     std::string(ATRACER_BINARY) + " " + args,
                                 &out);
    EXPECT_EQ(std::to_string(code), r.exit) << r.file << ": " << out;  // -1: killed by a signal
    std::string expected = r.message;
    for (std::size_t at; (at = expected.find("$F")) != std::string::npos;) expected.replace(at, 2, f);
    // Exit 0: a warning, or "info: TEXT" for an input that used to load wrong and must show TEXT in `info`.
    if (expected.starts_with("info: ")) expected = expected.substr(6);
    else expected = (r.exit == "0" ? "warning: " : "atracer: error: ") + expected;
    EXPECT_NE(out.find(expected), std::string::npos) << r.file << "\n  expected: " << expected << "\n  got: " << out;
  }
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (name != "helpers") {
      EXPECT_TRUE(listed.count(name)) << name << " has no row in docs/bad-inputs.md";
    }
  }
}

TEST(BadObj, MissingFile) {
  expect_error([] { load_scene_path("/nonexistent/scene.obj"); }, {"/nonexistent/scene.obj", "no such file"});
}

TEST(BadObj, TruncatedMidFace) {
  const std::string p = obj("truncated", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2");
  expect_error([&] { load_obj_sequence({p}); }, {p + ":5:", "face needs at least 3 vertices, found 2"});
}

TEST(BadObj, TruncatedMidVertex) {
  const std::string p = obj("truncated_v", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nv 0.5 0.");
  expect_error([&] { load_obj_sequence({p}); }, {p + ":5:", "vertex needs 3 coordinates, found 2"});
}

TEST(BadObj, TruncatedRealFrame) {
  ATRACER_REQUIRE_SHARED_SCENES();
  std::ifstream in(shared_scenes() + "/wooddoll/wooddoll_00.obj");
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  // Cut inside the last face line, after its first corner.
  const std::size_t last = text.rfind("\nf ");
  ASSERT_NE(last, std::string::npos);
  const std::size_t line = static_cast<std::size_t>(std::count(text.begin(), text.begin() + static_cast<long>(last) + 1, '\n')) + 1;
  const std::string p = obj("truncated_real", text.substr(0, last + 1 + text.find(' ', last + 3) - last));
  expect_error([&] { load_obj_sequence({p}); }, {p + ":" + std::to_string(line) + ":", "face needs at least 3 vertices"});
}

TEST(BadObj, FaceIndexOutOfRange) {
  const std::string p = obj("range", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 7\n");
  expect_error([&] { load_obj_sequence({p}); }, {p + ":5:", "vertex 7", "only 3 vertices"});
}

TEST(BadObj, RelativeIndexBeforeTheFirstVertex) {
  const std::string p = obj("relative", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n");
  expect_error([&] { load_obj_sequence({p}); }, {p + ":4:", "relative vertex index -4"});
}

TEST(BadObj, IndexZero) {
  const std::string p = obj("zero", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n");
  expect_error([&] { load_obj_sequence({p}); }, {p + ":4:", "index 0 is invalid"});
}

TEST(BadObj, NanAndInfiniteCoordinates) {
  const std::string p = obj("nan", "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n");
  expect_error([&] { load_obj_sequence({p}); }, {p + ":2:", "'nan' is not finite"});
  const std::string q = obj("inf", "v 0 0 0\nv 1 0 0\nv 0 inf 0\nf 1 2 3\n");
  expect_error([&] { load_obj_sequence({q}); }, {q + ":3:", "not finite"});
  const std::string r = obj("garbage", "v 0 0 0\nv 1 x 0\nv 0 1 0\nf 1 2 3\n");
  expect_error([&] { load_obj_sequence({r}); }, {r + ":2:", "'x' is not a number"});
}

TEST(BadObj, FaceCornerWithoutVertexIndex) {
  const std::string p = obj("corner", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 /3\n");
  expect_error([&] { load_obj_sequence({p}); }, {p + ":4:", "does not start with a vertex index"});
}

TEST(BadObj, EmptySceneAndNoFaces) {
  const std::string p = obj("empty", "");
  expect_error([&] { load_obj_sequence({p}); }, {p, "no faces"});
  const std::string q = obj("nofaces", "# only vertices\nv 0 0 0\nv 1 0 0\n");
  expect_error([&] { load_obj_sequence({q}); }, {q, "no faces"});
}

TEST(BadObj, NothingMatchesAPatternOrGlob) {
  expect_error([] { load_scene_path("/nonexistent/f_%02d.obj"); }, {"no file matches this frame pattern"});
  expect_error([] { load_scene_path("/nonexistent/*.obj"); }, {"no file matches this glob"});
  const std::string dir = temp_dir("emptydir");
  expect_error([&] { load_scene_path(dir); }, {dir, "holds no .obj files"});
}

TEST(BadObj, UnknownExtension) {
  const std::string dir = temp_dir("ext");
  write_text(dir + "/a.xyz", "1 2 3");
  expect_error([&] { load_scene_path(dir + "/a.xyz"); }, {"a.xyz", "unknown scene format"});
}

TEST(BadCatalog, InvalidJsonUnknownKeysAndNames) {
  expect_error([] { Catalog::parse("{\"scenes\": {", "c.json"); }, {"c.json", "invalid JSON"});
  expect_error([] { Catalog::parse(R"({"scenes": {"a": {"path": "x.obj", "colour": 1}}})", "c.json"); },
               {"scenes.a", "unknown key 'colour'"});
  expect_error([] { Catalog::parse(R"({"scenes": {"a": {"path": "x.obj", "generator": "marbles"}}})", "c.json"); },
               {"exactly one of 'generator' and 'path'"});
  expect_error([] { Catalog::parse(R"({"scenes": {"a": {"path": "x.obj", "camera": {"eye": [1, 2]}}}})", "c.json"); },
               {"camera.eye", "3 numbers"});
  expect_error([] { Catalog::parse(R"({"scenes": {"a": {"generator": "teapot"}}})", "c.json").load("a", ""); },
               {"unknown generator 'teapot'"});
  expect_error([] { Catalog::builtin().load("no-such-scene", ""); }, {"unknown scene 'no-such-scene'", "marbles"});
  expect_error([] { Catalog::load("/nonexistent/catalog.json"); }, {"/nonexistent/catalog.json", "cannot open"});
  // Regression for fuzz_catalog: a number that overflows threw nlohmann's out_of_range, uncaught.
  expect_error([] { Catalog::parse("{\"scenes\": {\"a\": {\"generator\": \"random\", \"params\": {\"seed\": 2222220000000000000000000000003691131e8053187880}}}}", "c.json"); },
               {"c.json", "invalid JSON", "number overflow"});
}

TEST(BadCatalog, CameraErrorsNameTheKeyToFix) {
  // They named the camera only ("scenes.t.camera: ..."), not which of its keys was wrong (issue 42).
  auto parse_camera = [](const std::string& camera) {
    Catalog::parse("{\"scenes\": {\"t\": {\"generator\": \"random\", \"camera\": {" + camera + "}}}}", "c.json");
  };
  expect_error([&] { parse_camera(R"("eye": [1e38, 0, 0], "look_at": [0, 0, 0])"); }, {"c.json: scenes.t.camera.eye: the eye is not a finite point"});
  expect_error([&] { parse_camera(R"("eye": [0, 0, 1], "look_at": [0, 0, 1])"); }, {"c.json: scenes.t.camera.look_at: the eye and the look-at point coincide"});
  expect_error([&] { parse_camera(R"("eye": [0, 0, 1], "look_at": [0, 0, 0], "up": [0, 0, 0])"); }, {"c.json: scenes.t.camera.up: the up vector is zero"});
  expect_error([&] { parse_camera(R"("eye": [0, 0, 1], "look_at": [0, 0, 0], "fov": 0)"); }, {"c.json: scenes.t.camera.fov: the field of view"});
  expect_error([&] { parse_camera(R"("eye": [0, 5, 0], "look_at": [0, 0, 0])"); },
               {"c.json: scenes.t.camera.up: the up vector is parallel to the view direction (not given: the default [0, 1, 0])"});
}

TEST(BadTexture, NotAnImage) {
  const std::string dir = temp_dir("tex");
  write_text(dir + "/t.png", "this is not a PNG");
  expect_error([&] { Texture::load(dir + "/t.png"); }, {"t.png", "cannot read image"});
}

TEST(BadTexture, TruncatedBinaryPpmIsAnErrorNotGarbage) {
  // Debian's stb_image returns garbage pixels for this file without our size check.
  const std::string dir = temp_dir("tex_ppm");
  write_text(dir + "/t.ppm", "P6\n# a comment\n4 4\n255\nshort");
  expect_error([&] { Texture::load(dir + "/t.ppm"); }, {"t.ppm", "truncated PNM", "48 bytes"});
  std::string full = "P6\n2 1\n255\n";
  full += std::string("\xff\x00\x00\x00\xff\x00", 6);
  write_text(dir + "/ok.ppm", full);
  const Texture t = Texture::load(dir + "/ok.ppm");
  EXPECT_EQ(t.width(), 2);
  EXPECT_FLOAT_EQ(t.texel(0, 0).x, 1.0f);
  EXPECT_FLOAT_EQ(t.texel(1, 0).y, 1.0f);
}

TEST(BadTexture, PlainPpmAndPgmAreReadLikeBinaryOnes) {
  // P3 and P2 (ASCII) were not read at all: stb_image knows only P5 and P6 (issue 42).
  const std::string dir = temp_dir("tex_plain");
  write_text(dir + "/p6.ppm", "P6\n2 2\n15\n" + std::string("\x0f\x00\x00\x00\x0f\x00\x00\x00\x05\x0f\x0f\x0f", 12));
  write_text(dir + "/p3.ppm", "P3\n# a comment\n2 2\n15\n15 0 0   0 15 0\n0 0 5 # and another\n15 15 15");  // no final newline
  int w6 = 0, h6 = 0, w3 = 0, h3 = 0;
  const std::vector<unsigned char> p6 = decode_image_rgb8(dir + "/p6.ppm", w6, h6);
  const std::vector<unsigned char> p3 = decode_image_rgb8(dir + "/p3.ppm", w3, h3);
  EXPECT_EQ(w3, 2);
  EXPECT_EQ(h3, 2);
  EXPECT_EQ(p3, p6) << "the same texels as the binary file";
  EXPECT_EQ(p3[8], 85) << "5 of 15, rescaled";
  write_text(dir + "/p2.pgm", "P2 2 1 255 0 200\n");
  int w = 0, h = 0;
  EXPECT_EQ(decode_image_rgb8(dir + "/p2.pgm", w, h), (std::vector<unsigned char>{0, 0, 0, 200, 200, 200}));
  EXPECT_EQ(Texture::load(dir + "/p3.ppm").width(), 2);
  // Malformed: each an error naming the file and line.
  write_text(dir + "/short.ppm", "P3\n2 2\n255\n1 2 3\n4 5\n");
  expect_error([&] { Texture::load(dir + "/short.ppm"); }, {"short.ppm:5:", "truncated plain PNM: the header promises 12 samples, the file has 5"});
  write_text(dir + "/short2.ppm", "P3\n4 1\n255\n1 2 3 4 5 6 7 8 9 10\n");
  expect_error([&] { Texture::load(dir + "/short2.ppm"); }, {"short2.ppm:4:", "the header promises 12 samples, the file has 10"});
  write_text(dir + "/word.ppm", "P3\n1 1\n255\n1 x 3\n");
  expect_error([&] { Texture::load(dir + "/word.ppm"); }, {"word.ppm:4:", "plain PNM sample 1: expected a whole number, got 'x'"});
  write_text(dir + "/glued.ppm", "P3\n1 1\n255\n1 2x 3\n");
  expect_error([&] { Texture::load(dir + "/glued.ppm"); }, {"glued.ppm:4:", "sample 1: expected a whole number, got '2x'"});
  write_text(dir + "/big.ppm", "P3\n1 1\n255\n1 2 99999999999999999999\n");
  expect_error([&] { Texture::load(dir + "/big.ppm"); }, {"big.ppm:4:", "sample 2 is 99999999999999999999, more than the maxval 255"});
  write_text(dir + "/huge.ppm", "P3\n1000000 1000000\n255\n1 2 3\n");
  expect_error([&] { Texture::load(dir + "/huge.ppm"); }, {"huge.ppm:", "the header promises 3000000000000 samples, the file has 3"});
}

}  // namespace
}  // namespace atracer::test
