// PLY: ASCII and binary (both byte orders) of the same mesh load identically;
// the real binary horse; bad input.
#include <gtest/gtest.h>

#include <array>
#include <bit>
#include <cstring>
#include <filesystem>
#include <functional>
#include <limits>
#include <optional>

#include "atracer/scene/catalog.h"
#include "atracer/scene/ply_format.h"
#include "atracer/scene/ply_loader.h"
#include "atracer/util/error.h"
#include "atracer/util/rng.h"
#include "test_util.h"

namespace atracer::test {
namespace {


struct Mesh {
  std::vector<Vec3> v;
  std::vector<std::vector<std::uint32_t>> faces;
};

Mesh test_mesh() {
  Mesh m;
  Rng rng(4);
  for (int i = 0; i < 50; ++i) m.v.push_back({rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)});
  for (int i = 0; i < 30; ++i) {
    const int n = 3 + static_cast<int>(rng.below(3));  // triangles, quads, pentagons
    std::vector<std::uint32_t> f;
    f.reserve(static_cast<std::size_t>(n));
    for (int k = 0; k < n; ++k) f.push_back(rng.below(50));
    m.faces.push_back(f);
  }
  return m;
}

std::string header(const char* format, const Mesh& m) {
  return std::string("ply\nformat ") + format + " 1.0\ncomment test\nelement vertex " + std::to_string(m.v.size()) +
         "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nelement face " +
         std::to_string(m.faces.size()) + "\nproperty list uchar int vertex_indices\nend_header\n";
}

template <class T>
void put(std::string& out, T value, bool big) {
  char b[sizeof(T)];
  std::memcpy(b, &value, sizeof(T));
  if (big != (std::endian::native == std::endian::big)) std::reverse(b, b + sizeof(T));
  out.append(b, sizeof(T));
}

std::string binary(const Mesh& m, bool big) {
  std::string s = header(big ? "binary_big_endian" : "binary_little_endian", m);
  for (const Vec3& v : m.v) { put(s, v.x, big); put(s, v.y, big); put(s, v.z, big); put<std::uint8_t>(s, 7, big); }
  for (const auto& f : m.faces) {
    put<std::uint8_t>(s, static_cast<std::uint8_t>(f.size()), big);
    for (std::uint32_t i : f) put<std::int32_t>(s, static_cast<std::int32_t>(i), big);
  }
  return s;
}

std::string ascii(const Mesh& m) {
  std::string s = header("ascii", m);
  char buf[128];
  for (const Vec3& v : m.v) { std::snprintf(buf, sizeof buf, "%.9g %.9g %.9g 7\n", static_cast<double>(v.x), static_cast<double>(v.y), static_cast<double>(v.z)); s += buf; }
  for (const auto& f : m.faces) {
    s += std::to_string(f.size());
    for (std::uint32_t i : f) s += " " + std::to_string(i);
    s += "\n";
  }
  return s;
}

TEST(Ply, AsciiAndBothBinaryOrdersLoadIdentically) {
  const Mesh m = test_mesh();
  const std::string dir = temp_dir("ply_same");
  write_text(dir + "/a.ply", ascii(m));
  write_text(dir + "/le.ply", binary(m, false));
  write_text(dir + "/be.ply", binary(m, true));
  const Scene a = load_ply(dir + "/a.ply"), le = load_ply(dir + "/le.ply"), be = load_ply(dir + "/be.ply");
  std::size_t expected = 0;
  for (const auto& f : m.faces) expected += f.size() - 2;
  EXPECT_EQ(a.triangle_count(), expected);
  EXPECT_EQ(a.indices, le.indices);
  EXPECT_EQ(a.indices, be.indices);
  std::vector<Vec3> pa, pl, pb;
  a.frames->positions(0, pa);
  le.frames->positions(0, pl);
  be.frames->positions(0, pb);
  EXPECT_EQ(pa, pl) << "%.9g round-trips floats exactly";
  EXPECT_EQ(pa, pb);
  EXPECT_EQ(pa, m.v);
  // Fixed fan: a quad (a b c d) becomes (a b c), (a c d).
  std::size_t t = 0;
  for (const auto& f : m.faces) {
    for (std::size_t k = 1; k + 1 < f.size(); ++k, ++t) {
      EXPECT_EQ(a.indices[3 * t], f[0]);
      EXPECT_EQ(a.indices[3 * t + 1], f[k]);
      EXPECT_EQ(a.indices[3 * t + 2], f[k + 1]);
    }
  }
}

TEST(Ply, TheBinaryHorse) {
  ATRACER_REQUIRE_SHARED_SCENES();
  const Scene s = Catalog::builtin().load("horse", shared_scenes());
  EXPECT_EQ(s.triangle_count(), 96966u);
  EXPECT_EQ(s.vertex_count, 48485u);
}

/// Both readers on `path`: the same error, or the same scene bit for bit.
void expect_fast_as_generic(const std::string& path, bool loads = false) {
  std::string errors[2];
  Scene scenes[2];
  const PlyReader readers[2] = {PlyReader::fast, PlyReader::generic};
  for (int r = 0; r < 2; ++r) {
    try {
      scenes[r] = load_ply(path, readers[r]);
    } catch (const Error& e) {
      errors[r] = e.what();
    }
  }
  EXPECT_EQ(errors[0], errors[1]) << path;
  if (loads) {
    EXPECT_EQ(errors[0], "") << path;
  }
  if (!errors[0].empty() || !errors[1].empty()) return;
  const Scene &a = scenes[0], &b = scenes[1];
  EXPECT_EQ(a.indices, b.indices) << path;
  EXPECT_EQ(a.material_ids, b.material_ids) << path;
  EXPECT_EQ(a.normal_indices, b.normal_indices) << path;
  std::vector<Vec3> pa, pb, na, nb;
  a.frames->positions(0, pa);
  b.frames->positions(0, pb);
  a.frames->normals(0, na);
  b.frames->normals(0, nb);
  auto bits = [](const std::vector<Vec3>& v) {
    std::vector<std::uint32_t> out;
    for (const Vec3& p : v)
      for (std::size_t c = 0; c < 3; ++c) out.push_back(std::bit_cast<std::uint32_t>(p[c]));
    return out;
  };
  EXPECT_EQ(bits(pa), bits(pb)) << path;
  EXPECT_EQ(bits(na), bits(nb)) << path;
}

// The binary fast path (whole elements from the bytes) against the generic
// reader: the horse, generated layouts it reads and ones it leaves, broken
// files (each must fail with the generic reader's message) and every
// bad-input row.
TEST(Ply, TheFastBinaryPathReadsAsTheGenericReader) {
  const std::string dir = temp_dir("ply_fast");
  const Mesh m = test_mesh();
  std::vector<std::string> files, loading;
  auto add = [&](const std::string& name, const std::string& text, bool loads = false) {
    write_text(dir + "/" + name + ".ply", text);
    (loads ? loading : files).push_back(dir + "/" + name + ".ply");
  };
  add("le", binary(m, false), true);
  add("be", binary(m, true), true);
  // Normals (one of them NaN: kept as 0), uint indices.
  std::string n = "ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
                  "property float nx\nproperty float ny\nproperty float nz\nelement face 2\nproperty list uchar uint vertex_indices\nend_header\n";
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float verts[4][6] = {{0, 0, 0, 0, 0, 1}, {1, 0, 0, 0, nan, 1}, {1, 1, 0, 0, 0, 1}, {0, 1, 0, 1, 0, 0}};
  for (const auto& v : verts)
    for (const float x : v) put(n, x, false);
  put<std::uint8_t>(n, 3, false);
  for (const std::uint32_t i : {0u, 1u, 2u}) put(n, i, false);
  put<std::uint8_t>(n, 4, false);
  for (const std::uint32_t i : {0u, 1u, 2u, 3u}) put(n, i, false);
  add("normals_uint", n, true);
  // Broken: a face index past the vertices, a NaN coordinate, a face of two corners, a truncated face.
  std::string bad_index = binary(m, false);
  bad_index[bad_index.size() - 2] = 0x7f;
  add("bad_index", bad_index);
  Mesh nan_mesh = m;
  nan_mesh.v[7].y = nan;
  add("nan_coordinate", binary(nan_mesh, false));
  Mesh two = m;
  two.faces[5] = {1, 2};
  add("two_corners", binary(two, false));
  std::string cut = binary(m, false);
  cut.resize(cut.size() - 3);
  add("truncated", cut);
  // The header's last line without its '\n' (the body swallowed into it):
  // the fast path once took the body as starting a byte past the file's
  // end and read past the buffer (fuzz_ply under ASan).
  std::string no_newline = "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                           "property float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\r";
  no_newline += std::string(36, '\0');
  add("header_without_newline", no_newline);
  // Left to the generic reader: double coordinates, a ushort-counted list, an extra face property.
  std::string d = "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\n"
                  "element face 1\nproperty list ushort int vertex_indices\nproperty uchar flags\nend_header\n";
  for (const double x : {0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0}) put(d, x, false);
  put<std::uint16_t>(d, 3, false);
  for (const std::int32_t i : {0, 1, 2}) put(d, i, false);
  put<std::uint8_t>(d, 9, false);
  add("generic_layouts", d, true);
  if (have_shared_scenes()) loading.push_back(shared_scenes() + "/horse-cyberware/horse.ply");
  for (const auto& e : std::filesystem::directory_iterator(std::string(ATRACER_SOURCE_DIR) + "/tests/bad-inputs"))
    if (e.path().extension() == ".ply") files.push_back(e.path().string());
  for (const std::string& f : loading) expect_fast_as_generic(f, true);
  for (const std::string& f : files) expect_fast_as_generic(f);
  EXPECT_GE(files.size(), 20u);
}

/// A (n+1)^2-vertex grid of 2n^2 triangles as binary little-endian PLY,
/// float x y z (and nx ny nz), uchar-int triangles: ply_direct's layouts.
std::string grid_ply(int n, bool normals) {
  std::string s = "ply\nformat binary_little_endian 1.0\nelement vertex " + std::to_string((n + 1) * (n + 1)) +
                  "\nproperty float x\nproperty float y\nproperty float z\n" +
                  (normals ? "property float nx\nproperty float ny\nproperty float nz\n" : "") + "element face " +
                  std::to_string(2 * n * n) + "\nproperty list uchar int vertex_indices\nend_header\n";
  for (int y = 0; y <= n; ++y)
    for (int x = 0; x <= n; ++x) {
      for (const float c : {static_cast<float>(x) * 0.25f, static_cast<float>(y) * 0.5f, static_cast<float>((x * y) % 7)}) put(s, c, false);
      if (normals)
        for (const float c : {0.0f, static_cast<float>(x % 3), 1.0f}) put(s, c, false);
    }
  for (int y = 0; y < n; ++y)
    for (int x = 0; x < n; ++x) {
      const std::int32_t a = y * (n + 1) + x, b = a + 1, c = a + n + 2, d = a + n + 1;
      for (const auto& t : {std::array<std::int32_t, 3>{a, b, c}, std::array<std::int32_t, 3>{a, c, d}}) {
        put<std::uint8_t>(s, 3, false);
        for (const std::int32_t i : t) put(s, i, false);
      }
    }
  return s;
}

TEST(Ply, TheDirectPathReadsAsTheGenericReader) {
  // Files of several of its 1 MiB pieces (90k vertices, 180k triangles):
  // read straight into the arrays when every value is good, else left to
  // the reader of the whole file, which names what is wrong.
  const std::string dir = temp_dir("ply_direct");
  const int n = 300;
  const std::size_t vertex_bytes = 12, face_bytes = 13;
  struct Case {
    std::string name;
    std::string text;
    bool direct;
  };
  std::vector<Case> cases;
  const std::string plain = grid_ply(n, false), with_normals = grid_ply(n, true);
  cases.push_back({"plain", plain, true});
  cases.push_back({"normals", with_normals, true});
  const std::size_t body = plain.find("end_header\n") + 11;
  const std::size_t faces_at = body + static_cast<std::size_t>((n + 1) * (n + 1)) * vertex_bytes;
  std::string bad_index = plain;  // in the last piece of faces
  const std::int32_t past = (n + 1) * (n + 1);
  std::memcpy(&bad_index[plain.size() - 4], &past, 4);
  cases.push_back({"bad_index_in_the_last_piece", bad_index, false});
  std::string nan = plain;  // a vertex of the second piece of positions
  const float q = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(&nan[body + 88000 * vertex_bytes + 4], &q, 4);
  cases.push_back({"nan_in_the_second_piece", nan, false});
  std::string quad = plain;  // a face's count 4 (eats the next face's count as an index): no longer all triangles
  quad[faces_at + 170000 * face_bytes] = 4;
  cases.push_back({"a_count_of_four", quad, false});
  const std::string small = grid_ply(4, false);
  cases.push_back({"small", small, true});
  cases.push_back({"trailing_byte", small + "x", false});
  cases.push_back({"truncated", small.substr(0, small.size() - 1), false});
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    const std::string path = dir + "/" + c.name + ".ply";
    write_text(path, c.text);
    EXPECT_EQ(ply::load_direct(path).has_value(), c.direct);
    expect_fast_as_generic(path, c.direct);
  }
  const std::optional<Scene> s = ply::load_direct(dir + "/normals.ply");
  ASSERT_TRUE(s.has_value());
  EXPECT_EQ(s->triangle_count(), 2u * n * n);
  std::vector<Vec3> normals;
  s->frames->normals(0, normals);
  ASSERT_EQ(normals.size(), static_cast<std::size_t>((n + 1) * (n + 1)));
  EXPECT_EQ(normals[5].y, 2.0f);
  // What it leaves to the whole-file reader at any size: ASCII, the other byte order, polygons, other properties.
  const Mesh m = test_mesh();
  write_text(dir + "/ascii.ply", ascii(m));
  write_text(dir + "/be.ply", binary(m, true));
  write_text(dir + "/polygons.ply", binary(m, false));
  for (const char* f : {"ascii", "be", "polygons"}) EXPECT_FALSE(ply::load_direct(dir + "/" + f + ".ply").has_value()) << f;
  EXPECT_FALSE(ply::load_direct(dir + "/missing.ply").has_value()) << "the whole-file reader names a missing file";
}

TEST(BadPly, ClearErrors) {
  const Mesh m = test_mesh();
  const std::string dir = temp_dir("ply_bad");
  write_text(dir + "/notply.ply", "plx\n");
  expect_error([&] { load_ply(dir + "/notply.ply"); }, {"notply.ply:1:", "not a PLY file"});
  write_text(dir + "/noend.ply", "ply\nformat ascii 1.0\nelement vertex 3\n");
  expect_error([&] { load_ply(dir + "/noend.ply"); }, {"noend.ply", "no 'end_header'"});
  write_text(dir + "/type.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty quad x\nend_header\n");
  expect_error([&] { load_ply(dir + "/type.ply"); }, {"type.ply:4:", "unknown property type 'quad'"});
  // A count larger than the file could hold: refused before allocating.
  std::string big = binary(m, false);
  big.replace(big.find("element vertex 50"), 17, "element vertex 900000000");
  write_text(dir + "/count.ply", big);
  expect_error([&] { load_ply(dir + "/count.ply"); }, {"count.ply", "count 900000000 is larger than the file could hold"});
  // Truncated binary body.
  const std::string full = binary(m, false);
  write_text(dir + "/trunc.ply", full.substr(0, full.size() - 10));
  expect_error([&] { load_ply(dir + "/trunc.ply"); }, {"trunc.ply", "unexpected end of file at byte"});
  // An index out of range, in ASCII: the line is named.
  std::string bad = ascii(m);
  bad.replace(bad.rfind('\n', bad.size() - 2) + 1, std::string::npos, "3 0 1 77\n");
  write_text(dir + "/index.ply", bad);
  expect_error([&] { load_ply(dir + "/index.ply"); }, {"index.ply:", "refers to vertex 77 of 50"});
  write_text(dir + "/nan.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                               "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n");
  expect_error([&] { load_ply(dir + "/nan.ply"); }, {"nan.ply:11:", "non-finite"});
}

TEST(BadPly, AnEmptyElementWithAHugeCountDoesNotSpin) {
  // Regression for fuzz_ply's timeout: an element without properties and a huge count.
  const std::string dir = temp_dir("ply_spin");
  write_text(dir + "/spin.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                                "element nothing 18446744073709551615\nelement face 1\nproperty list uchar int vertex_indices\n"
                                "end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
  EXPECT_EQ(load_ply(dir + "/spin.ply").triangle_count(), 1u);
  write_text(dir + "/count.ply", "ply\nformat ascii 1.0\nelement vertex 3prop\nend_header\n");
  expect_error([&] { load_ply(dir + "/count.ply"); }, {"count.ply:3:", "whole-number count"});
}

TEST(BadPly, AHugeFaceIndexIsAnErrorNotUndefinedBehaviour) {
  // Regression for fuzz_ply's first finding: the message converted the index to long long.
  const std::string dir = temp_dir("ply_huge");
  write_text(dir + "/huge.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                                "element face 1\nproperty list uchar float vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 1.11111e81\n");
  expect_error([&] { load_ply(dir + "/huge.ply"); }, {"huge.ply:13:", "refers to vertex 1.11111e+81 of 3"});
  write_text(dir + "/nanidx.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                                  "element face 1\nproperty list uchar float vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 nan\n");
  expect_error([&] { load_ply(dir + "/nanidx.ply"); }, {"refers to vertex nan of 3"});
}

}  // namespace
}  // namespace atracer::test
