#pragma once
// Helpers shared by the hostile-input tests (tests/hostile_*_test.cpp): the
// atracer binary, a small quad scene and rays through it, file types, folder
// listings, CSV records, query text compared with a tolerance and a PNG whose
// header claims any size. Everything they make lives in the tests' own
// temporary folders.
#include <sys/stat.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include "atracer/render/image.h"
#include "test_util.h"

namespace atracer::test {

inline const std::string kBin = ATRACER_BINARY;

/// A small OBJ (two triangles) at path.
inline void write_quad_obj(const std::string& path) {
  write_text(path, "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n");
}

/// Text rays through the quad.
inline std::string quad_rays(const std::string& dir) {
  std::string p = dir + "/rays.txt";
  write_text(p, "0.25 0.25 1 0 0 -1\n0.75 0.75 1 0 0 -1\n5 5 1 0 0 -1\n");
  return p;
}

inline bool is_char_device(const std::string& p) {
  struct stat st{};
  return ::lstat(p.c_str(), &st) == 0 && S_ISCHR(st.st_mode);
}
inline bool is_fifo(const std::string& p) {
  struct stat st{};
  return ::lstat(p.c_str(), &st) == 0 && S_ISFIFO(st.st_mode);
}
inline bool is_symlink(const std::string& p) {
  struct stat st{};
  return ::lstat(p.c_str(), &st) == 0 && S_ISLNK(st.st_mode);
}

/// Names in dir (dot files too).
inline std::vector<std::string> listing(const std::string& dir) {
  std::vector<std::string> out;
  for (const auto& e : std::filesystem::directory_iterator(dir)) out.push_back(e.path().filename().string());
  std::sort(out.begin(), out.end());
  return out;
}

/// RFC 4180 records of a CSV text.
inline std::vector<std::vector<std::string>> parse_csv(const std::string& text) {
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

/// Expects query's hit lines to match `reference` token for token; numbers may
/// differ by `rel` relative (Embree's AVX2 and AVX-512 kernels round t, u and v
/// differently: 0.99999994 where ours give 1), words must be equal.
inline void expect_hits_near(const std::string& text, const std::string& reference, double rel, const std::string& label) {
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

/// A valid PNG of w x h pixels made of one filled row of zlib-stored data: stb
/// reads its header (w x h) before decoding, which is all the check needs.
inline std::string png_claiming(std::uint32_t w, std::uint32_t h) {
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

}  // namespace atracer::test
