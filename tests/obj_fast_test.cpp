// The OBJ loader's fast path (obj_text.h, issue 46) against tinyobjloader's
// path: the same scene, bit for bit, on every shared OBJ, on generated files
// that use each construct the fast path reads, on files it must leave to
// tinyobjloader, and the same error on every bad-input row.
#include <gtest/gtest.h>

#include <atomic>
#include <bit>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "atracer/scene/obj_loader.h"
#include "atracer/scene/obj_text.h"
#include "atracer/util/error.h"
#include "atracer/util/file_io.h"
#include "atracer/util/rng.h"
#include "test_util.h"

namespace fs = std::filesystem;

namespace atracer::test {
namespace {

template <class T>
bool same_bytes(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}

/// Every field of the two loads, numbers compared bit for bit.
void expect_same_scene(const Scene& a, const Scene& b, const std::string& what) {
  SCOPED_TRACE(what);
  EXPECT_EQ(a.vertex_count, b.vertex_count);
  EXPECT_EQ(a.indices, b.indices);
  EXPECT_EQ(a.material_ids, b.material_ids);
  EXPECT_EQ(a.texcoord_indices, b.texcoord_indices);
  EXPECT_EQ(a.normal_indices, b.normal_indices);
  EXPECT_TRUE(same_bytes(a.texcoords, b.texcoords));
  EXPECT_EQ(a.warnings, b.warnings);
  ASSERT_EQ(a.materials.size(), b.materials.size());
  for (std::size_t m = 0; m < a.materials.size(); ++m) {
    const Material &x = a.materials[m], &y = b.materials[m];
    EXPECT_EQ(x.name, y.name);
    for (std::size_t c = 0; c < 3; ++c) EXPECT_EQ(std::bit_cast<std::uint32_t>(x.diffuse[c]), std::bit_cast<std::uint32_t>(y.diffuse[c])) << x.name;
    EXPECT_EQ(x.illum, y.illum);
    EXPECT_EQ(x.diffuse_map != nullptr, y.diffuse_map != nullptr);
  }
  ASSERT_EQ(a.frames->frame_count(), b.frames->frame_count());
  EXPECT_EQ(a.frames->normal_count(), b.frames->normal_count());
  for (std::size_t f = 0; f < a.frames->frame_count(); ++f) {
    std::vector<Vec3> pa, pb, na, nb;
    a.frames->positions(f, pa);
    b.frames->positions(f, pb);
    EXPECT_TRUE(same_bytes(pa, pb)) << "frame " << f << " positions";
    a.frames->normals(f, na);
    b.frames->normals(f, nb);
    EXPECT_TRUE(same_bytes(na, nb)) << "frame " << f << " normals";
  }
  EXPECT_EQ(a.topologies.size(), b.topologies.size());
}

bool fast_path_reads(const std::string& path) {
  return read_obj_text(read_input_file(path, "OBJ file"), path, 2).has_value();
}

void expect_same_load(const std::vector<std::string>& files) {
  const Scene fast = load_obj_sequence(files, ObjReader::fast);
  const Scene tiny = load_obj_sequence(files, ObjReader::tinyobjloader);
  expect_same_scene(fast, tiny, files.front());
}

TEST(ObjFast, LoadsEverySharedObjAsTinyobjloaderDoes) {
  ATRACER_REQUIRE_SHARED_SCENES();
  std::size_t files = 0;
  for (const auto& e : fs::recursive_directory_iterator(shared_scenes())) {
    if (e.path().extension() != ".obj") continue;
    const std::string path = e.path().string();
    EXPECT_TRUE(fast_path_reads(path)) << path << ": the fast path left it to tinyobjloader";
    expect_same_load({path});
    ++files;
  }
  EXPECT_GE(files, 8u) << "the shared scenes' OBJ files";
}

TEST(ObjFast, LoadsASequenceWhoseTopologyChangesAsTinyobjloaderDoes) {
  const std::string dir = temp_dir("obj_fast_sequence");
  std::ofstream(dir + "/a.obj") << "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\n";
  std::ofstream(dir + "/b.obj") << "v 0 0 0.5\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\n";
  std::ofstream(dir + "/c.obj") << "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n";
  for (const char* f : {"a", "b", "c"}) EXPECT_TRUE(fast_path_reads(dir + "/" + f + ".obj")) << f;
  expect_same_load({dir + "/a.obj", dir + "/b.obj", dir + "/c.obj"});
}

/// A file of `text` (and `mtl` beside it as m.mtl).
std::string write_obj(const std::string& name, const std::string& text, const std::string& mtl = "") {
  const std::string dir = temp_dir("obj_fast_" + name);
  if (!mtl.empty()) std::ofstream(dir + "/m.mtl") << mtl;
  std::string path = dir + "/" + name + ".obj";
  std::ofstream(path, std::ios::binary) << text;
  return path;
}

const char* const kMtl = "newmtl red\nKd 1 0 0\nnewmtl blue\nKd 0 0 1\nnewmtl green\nKd 0 1 0\n";

TEST(ObjFast, ReadsEachConstructAsTinyobjloaderDoes) {
  struct Case {
    const char* name;
    std::string text;
  };
  const std::string grid = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nv 2 1 0\n";
  const std::vector<Case> cases = {
      {"numbers", "v +1.5 -0 3e2\nv 1.2345678901234 -2.5E-3 0.0e0\nv 0.000000012 123456789.123 7\nv 1e-40 -1e38 4.\nf 1 2 3\nf 2 3 4\n"},
      {"corners", grid + "vt 0 0\nvt 1 0 0.5\nvt 1 1\nvn 0 0 1\nvn 0 0 -1 extra\n"
                         "f 1/1/1 2/2/1 3/3/1\nf 1//2 3//2 4//2\nf 1/1 3/3 4/2\nf 1 2 3 4\nf 2 5 6 3\n"},
      {"mixed_corners", grid + "vt 0 0\nvn 0 0 1\nf 1/1 2/1 3/1\nf 1 3 4\nf 2//1 5//1 6//1\n"},
      {"polygon", grid + "f 1 2 5 6 3 4\n"},
      {"crlf_tabs_comments", "# made by hand\r\nv\t0 0 0\r\n  v 1 0 0 # a comment\r\nv 0 1 0\r\n\r\n\tf 1\t2  3\r\n"},
      {"groups", grid + "o thing\ng part\ns 1\nf 1 2 3\ng left right\ns off\nf 1 3 4\n"},
      {"materials", "mtllib m.mtl\n" + grid + "f 1 2 3\nusemtl red\nf 1 3 4\nusemtl blue\nusemtl nothing\nf 2 5 6\nusemtl green\nf 2 6 3\nusemtl red\nf 1 2 3\n"},
      {"missing_mtl", "mtllib gone.mtl\nusemtl red\n" + grid + "f 1 2 3\n"},
      {"forward_refs", "f 1 2 3\nv 0 0 0\nv 1 0 0\nv 0 1 0\n"},
      // `fo` is `f`; a group without a name is a warning that names its line.
      {"fo_and_empty_groups", "mtllib m.mtl\n" + grid + "g\nfo 1 2 3\nusemtl red\ng \t\nf 2 5 6\n# two\n\ng\nf 1 3 4\n"},
  };
  for (const Case& c : cases) {
    const std::string path = write_obj(c.name, c.text, kMtl);
    EXPECT_TRUE(fast_path_reads(path)) << c.name;
    expect_same_load({path});
  }
}

TEST(ObjFast, ReadsAFileOfManyChunksAsTinyobjloaderDoes) {
  // About 4 MiB: chunks of 1 MiB, each fanning its own faces. Normals first
  // appear in a later chunk (the earlier chunks' corners have none), usemtl
  // lines fall in different chunks, and in the second file one face of the
  // last chunk has no texture coordinate (so the file has none).
  for (const bool one_without_vt : {false, true}) {
    std::string text = "mtllib m.mtl\n";
    const int n = 230;
    for (int y = 0; y <= n; ++y)
      for (int x = 0; x <= n; ++x) text += "v " + std::to_string(x) + " " + std::to_string(y) + " " + std::to_string((x * y) % 5) + ".25\n";
    text += "vt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\nvn 0 1 0\n";
    int quad = 0;
    for (int y = 0; y < n; ++y)
      for (int x = 0; x < n; ++x, ++quad) {
        const int a = y * (n + 1) + x + 1, b = a + 1, c = a + n + 2, d = a + n + 1;
        const int third = quad * 3 / (n * n);  // 0, 1, 2: through the file
        if (quad == n * n / 4) text += "usemtl red\n";
        if (quad == n * n / 2) text += "usemtl blue\n";
        if (quad == 3 * n * n / 4) text += "usemtl green\n";
        auto corner = [&](int v, int t) {
          std::string s = " " + std::to_string(v) + "/" + std::to_string(t);
          if (third == 1) s += "/" + std::to_string(1 + quad % 2);
          return s;
        };
        if (one_without_vt && quad == n * n - 2) text += "f " + std::to_string(a) + " " + std::to_string(b) + " " + std::to_string(c) + "\n";
        else if (quad % 3 == 0) text += "f" + corner(a, 1) + corner(b, 2) + corner(c, 3) + corner(d, 1) + "\n";
        else text += "f" + corner(a, 1) + corner(b, 2) + corner(c, 3) + "\nf" + corner(a, 1) + corner(c, 3) + corner(d, 2) + "\n";
      }
    ASSERT_GT(text.size(), std::size_t{3} << 20);
    const std::string path = write_obj(one_without_vt ? "chunks_without_vt" : "chunks", text, kMtl);
    EXPECT_TRUE(fast_path_reads(path));
    expect_same_load({path});
    const Scene s = load_obj_sequence({path}, ObjReader::fast);
    EXPECT_EQ(s.texcoord_indices.empty(), one_without_vt);
    EXPECT_FALSE(s.normal_indices.empty());
  }
}

TEST(ObjFast, LeavesWhatItDoesNotReadToTinyobjloader) {
  const std::string tri = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
  const std::vector<std::pair<const char*, std::string>> cases = {
      {"relative", tri + "f -3 -2 -1\n"},
      {"line", tri + "l 1 2\nf 1 2 3\n"},
      {"lone_cr", "v 0 0 0\rv 1 0 0\rv 0 1 0\rf 1 2 3\r"},
      {"leading_dot", "v .5 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"},
      {"hex", "v 0x1p3 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"},
      {"vt_one_number", tri + "vt 0.5\nf 1/1 2/1 3/1\n"},
      {"big_face", [] {
         std::string t;
         for (int i = 0; i < 300; ++i) t += "v " + std::to_string(i) + " " + std::to_string(i % 7) + " 0\n";
         t += "f";
         for (int i = 1; i <= 300; ++i) t += " " + std::to_string(i);
         return t + "\n";
       }()},
  };
  for (const auto& [name, text] : cases) {
    const std::string path = write_obj(name, text);
    EXPECT_FALSE(fast_path_reads(path)) << name;
    expect_same_load({path});
  }
}

/// Both readers on `path`: the same error, or the same scene.
void expect_same_outcome(const std::string& path) {
  std::string errors[2];
  Scene scenes[2];
  const ObjReader readers[2] = {ObjReader::fast, ObjReader::tinyobjloader};
  for (int r = 0; r < 2; ++r) {
    try {
      scenes[r] = load_obj_sequence({path}, readers[r]);
    } catch (const Error& e) {
      errors[r] = e.what();
    }
  }
  EXPECT_EQ(errors[0], errors[1]) << path;
  if (errors[0].empty() && errors[1].empty()) expect_same_scene(scenes[0], scenes[1], path);
}

TEST(ObjFast, LeavesAnExponentOfMoreThanFourDigitsToTinyobjloader) {
  // Ten digits once overflowed the fast path's exponent (UBSan, hostile_numbers_test).
  for (const char* e : {"1e2147483649", "1e-2147483649", "1e+00001", "1e99999999999999999999"}) {
    const std::string path = write_obj("long_exponent", std::string("v ") + e + " 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
    EXPECT_FALSE(fast_path_reads(path)) << e;
    expect_same_outcome(path);
  }
}

TEST(ObjFast, RandomFilesLoadOrFailAsWithTinyobjloader) {
  // Lines drawn from the constructs both readers meet, well formed or not
  // (fixed seed): every file must load the same, or fail with the same message.
  const char* const keys[] = {"v", "v", "v", "vt", "vn", "f", "f", "fo", "g", "o", "s", "usemtl", "mtllib", "#", "l", "vp", ""};
  const char* const items[] = {"1", "-0.5", "1e3", "2.25e-2", "+2.25", ".5", "1e", "0x1p3", "nan", "1e39", "1.234567891",
                               "1", "2/1", "3//1", "1/1/1", "-1", "0", "4/", "99", "2/1/", "red", "m.mtl", "x"};
  const char* const ends[] = {"\n", "\n", "\n", "\r\n", "\r"};
  const char* const good[] = {"v 1 -0.5 2.25e-2", "v 1.234567891 0 -7", "vt 0.5 1", "vn 0 0 1", "f 1 2 3", "f 1/1 2/1 3/1 4/1",
                              "f 1//1 2//1 3//1", "fo 4 3 2", "usemtl red", "usemtl blue", "usemtl none", "mtllib m.mtl",
                              "g part", "g", "o x", "s 1", "# c", ""};
  Rng rng(46);
  const std::string dir = temp_dir("obj_fast_random");
  std::ofstream(dir + "/m.mtl") << kMtl;
  std::size_t fast = 0;
  for (int file = 0; file < 400; ++file) {
    std::string text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 1\nvt 0 0\nvn 0 0 1\n";
    const unsigned lines = 1 + rng.below(12);
    for (unsigned l = 0; l < lines; ++l) {
      if (rng.below(8) != 0) {
        text += std::string(good[rng.below(std::size(good))]) + (rng.below(6) == 0 ? "\r\n" : "\n");
        continue;
      }
      text += keys[rng.below(std::size(keys))];
      const unsigned n = rng.below(6);
      for (unsigned k = 0; k < n; ++k) text += std::string(rng.below(4) == 0 ? "\t" : " ") + items[rng.below(std::size(items))];
      text += ends[rng.below(std::size(ends))];
    }
    if (rng.below(2) == 0) text += "f 1 2 3\n";
    const std::string path = dir + "/r" + std::to_string(file) + ".obj";
    std::ofstream(path, std::ios::binary) << text;
    if (fast_path_reads(path)) ++fast;
    expect_same_outcome(path);
  }
  EXPECT_GT(fast, 40u) << "files the fast path read";
}

TEST(ObjFast, StopsWhenAskedTo) {
  std::string text;
  for (int i = 0; i < 70000; ++i) text += "v 1 2 3\n";
  text += "f 1 2 3\n";
  std::atomic<bool> stop{true};
  set_interrupt_flag(&stop);
  std::string what;
  try {
    (void)read_obj_text(text, "big.obj", 2);
  } catch (const Interrupted& e) {
    what = e.what();
  }
  set_interrupt_flag(nullptr);
  EXPECT_NE(what.find("big.obj: interrupted"), std::string::npos) << what;
  EXPECT_TRUE(read_obj_text(text, "big.obj", 2).has_value()) << "once the flag is gone";
}

TEST(ObjFast, GivesTinyobjloadersErrorOnEveryBadInputRow) {
  std::size_t rows = 0;
  for (const auto& e : fs::directory_iterator(std::string(ATRACER_SOURCE_DIR) + "/tests/bad-inputs")) {
    const std::string name = e.path().filename().string();
    if (e.path().extension() != ".obj") continue;
    std::string fast, tiny;
    try {
      (void)load_obj_sequence({e.path().string()}, ObjReader::fast);
    } catch (const Error& err) {
      fast = err.what();
    }
    try {
      (void)load_obj_sequence({e.path().string()}, ObjReader::tinyobjloader);
    } catch (const Error& err) {
      tiny = err.what();
    }
    EXPECT_EQ(fast, tiny) << name;
    if (tiny.empty()) expect_same_load({e.path().string()});  // a row of warnings only
    ++rows;
  }
  EXPECT_GE(rows, 20u) << "the OBJ rows of tests/bad-inputs";
}

}  // namespace
}  // namespace atracer::test
