// PLY: ASCII and binary (both byte orders) of the same mesh load identically;
// the real binary horse; bad input.
#include <gtest/gtest.h>

#include <bit>
#include <cstring>
#include <functional>

#include "atracer/scene/catalog.h"
#include "atracer/scene/ply_loader.h"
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
