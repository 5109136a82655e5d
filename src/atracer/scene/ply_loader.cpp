#include "atracer/scene/ply_loader.h"

#include <algorithm>
#include <atomic>
#include <bit>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <thread>

#include "atracer/scene/ply_format.h"
#include "atracer/util/aligned.h"
#include "atracer/util/error.h"
#include "atracer/util/file_io.h"
#include "atracer/util/parallel.h"
#include "atracer/util/parse.h"

namespace atracer {
namespace {

using ply::Element;
using ply::Format;
using ply::Property;
using ply::Type;
using ply::size_of;


/// Reads values from the body, ASCII or binary, tracking the position for errors.
class Body {
 public:
  Body(const std::string& path, const std::string& data, std::size_t pos, std::size_t line, Format f)
      : path_(path), data_(data), pos_(pos), line_(line), format_(f) {}

  double read(Type t, const char* what) {
    if (format_ == Format::Ascii) {
      const double v = ascii(what);
      // An integer property must hold a whole number: 3.9 is not vertex 3.
      if (t != Type::F32 && t != Type::F64 && std::isfinite(v) && v != std::floor(v)) {
        char buf[40];
        std::snprintf(buf, sizeof buf, "%.9g", v);
        fail(std::string("expected ") + what + " (a whole number), got " + buf);
      }
      return v;
    }
    const int n = size_of(t);
    if (pos_ + static_cast<std::size_t>(n) > data_.size())
      throw Error(path_, 0, std::string("unexpected end of file at byte ") + std::to_string(pos_) + ": expected " + what);
    unsigned char b[8];
    std::memcpy(b, data_.data() + pos_, static_cast<std::size_t>(n));
    pos_ += static_cast<std::size_t>(n);
    const bool swap = (format_ == Format::Big) != (std::endian::native == std::endian::big);
    if (swap) std::reverse(b, b + n);
    switch (t) {
      case Type::I8: { std::int8_t v; std::memcpy(&v, b, 1); return v; }
      case Type::U8: return b[0];
      case Type::I16: { std::int16_t v; std::memcpy(&v, b, 2); return v; }
      case Type::U16: { std::uint16_t v; std::memcpy(&v, b, 2); return v; }
      case Type::I32: { std::int32_t v; std::memcpy(&v, b, 4); return v; }
      case Type::U32: { std::uint32_t v; std::memcpy(&v, b, 4); return v; }
      case Type::F32: { float v; std::memcpy(&v, b, 4); return static_cast<double>(v); }
      default: { double v; std::memcpy(&v, b, 8); return v; }
    }
  }
  [[noreturn]] void fail(const std::string& what) const {
    if (format_ == Format::Ascii) throw Error(path_, line_, what);
    throw Error(path_, 0, what + " (at byte " + std::to_string(pos_) + ")");
  }
  std::size_t remaining() const { return pos_ < data_.size() ? data_.size() - pos_ : 0; }
  /// Where the next value starts, and a jump there (the fast paths'; binary only).
  std::size_t position() const { return pos_; }
  void seek(std::size_t pos) { pos_ = pos; }
  const std::string& data() const { return data_; }
  /// After the last element: nothing but whitespace (ASCII) or nothing at all (binary).
  void expect_end() {
    if (format_ == Format::Ascii) {
      while (pos_ < data_.size() && std::isspace(static_cast<unsigned char>(data_[pos_]))) {
        if (data_[pos_] == '\n') ++line_;
        ++pos_;
      }
      if (pos_ < data_.size()) {
        std::size_t e = pos_;
        while (e < data_.size() && !std::isspace(static_cast<unsigned char>(data_[e]))) ++e;
        fail("unexpected data after the last element: " + quote_token(std::string_view(data_).substr(pos_, e - pos_)));
      }
    } else if (pos_ < data_.size()) {
      fail(std::to_string(data_.size() - pos_) + " unexpected byte(s) after the last element");
    }
  }

 private:
  double ascii(const char* what) {
    while (pos_ < data_.size() && std::isspace(static_cast<unsigned char>(data_[pos_]))) {
      if (data_[pos_] == '\n') ++line_;
      ++pos_;
    }
    if (pos_ >= data_.size()) throw Error(path_, line_, std::string("unexpected end of file: expected ") + what);
    const char* start = data_.c_str() + pos_;
    char* end = nullptr;
    const double v = std::strtod(start, &end);
    if (end == start) {
      std::size_t e = pos_;
      while (e < data_.size() && !std::isspace(static_cast<unsigned char>(data_[e]))) ++e;
      throw Error(path_, line_, std::string("expected ") + what + ", got " + quote_token(std::string_view(data_).substr(pos_, e - pos_)));
    }
    pos_ += static_cast<std::size_t>(end - start);
    return v;
  }

  const std::string& path_;
  const std::string& data_;
  std::size_t pos_, line_;
  Format format_;
};

/// The binary fast paths over the file in memory (issue 46), for a file the
/// direct path (ply_direct.cpp) declined: whole elements of the common
/// layouts read straight from the bytes, in the host's byte order. Each
/// returns false, having read nothing, where its element is not of its
/// layout or holds anything the generic reader reports (a non-finite
/// coordinate, a bad index, too few bytes); the generic reader then reads
/// the element and names what is wrong.

/// A vertex element of ply::vertex_layout's.
bool fast_vertices(const std::string& path, const Element& e, Body& body, const ply::Fields& f, bool with_normals,
                   std::vector<Vec3>& positions, std::vector<Vec3>& normals, unsigned threads) {
  const std::optional<ply::VertexLayout> layout = ply::vertex_layout(e, f, with_normals);
  if (!layout || e.count > body.remaining() / layout->stride) return false;
  const char* const bytes = body.data().data() + body.position();
  const std::size_t first = ply::grow_vertices(positions, normals, e.count, with_normals);
  std::atomic<bool> bad{false};
  parallel_chunks(e.count, threads, [&](std::size_t begin, std::size_t end) {
    check_interrupt(path);
    if (!ply::unpack_vertices(*layout, bytes + begin * layout->stride, end - begin, positions.data() + first + begin,
                              with_normals ? normals.data() + first + begin : nullptr))
      bad = true;
  }, 65536);
  if (bad) {
    positions.resize(first);
    if (with_normals) normals.resize(first);
    return false;
  }
  body.seek(body.position() + e.count * layout->stride);
  return true;
}

/// A face element of ply::face_is_signed's, each face fanned as the generic reader fans it.
bool fast_faces(const std::string& path, const Element& e, const ply::Fields& f, Body& body, std::size_t vertices,
                std::vector<std::uint32_t>& indices, std::vector<std::uint32_t>& material_ids, unsigned threads) {
  const std::optional<bool> is_signed = ply::face_is_signed(e, f);
  if (!is_signed) return false;
  const std::string& data = body.data();
  const std::size_t first = indices.size();
  std::size_t pos = body.position();
  // All triangles (the common case): records of 13 bytes, read in parallel.
  if (e.count <= body.remaining() / ply::kTriangleBytes) {
    reserve_filled(indices, first + 3 * e.count);
    indices.resize(first + 3 * e.count);
    std::atomic<bool> bad{false};
    parallel_chunks(e.count, threads, [&](std::size_t begin, std::size_t end) {
      check_interrupt(path);
      if (!ply::unpack_triangles(data.data() + pos + begin * ply::kTriangleBytes, end - begin, *is_signed, vertices,
                                 indices.data() + first + 3 * begin))
        bad = true;
    }, 65536);
    if (!bad) {
      reserve_filled(material_ids, material_ids.size() + e.count);
      material_ids.resize(material_ids.size() + e.count, 0);
      body.seek(pos + e.count * ply::kTriangleBytes);
      return true;
    }
    indices.resize(first);  // a polygon, or a bad index: read one face at a time
  }
  auto valid = [&](std::uint32_t v) { return !(*is_signed && static_cast<std::int32_t>(v) < 0) && v < vertices; };
  indices.reserve(first + 3 * e.count);
  std::uint32_t corners[255];
  for (std::size_t r = 0; r < e.count; ++r) {
    if ((r & 0xffff) == 0) check_interrupt(path);
    const std::size_t n = pos < data.size() ? static_cast<unsigned char>(data[pos]) : 0;
    if (n < 3 || data.size() - pos - 1 < 4 * n) {
      indices.resize(first);
      return false;
    }
    std::memcpy(corners, data.data() + pos + 1, 4 * n);
    for (std::size_t c = 0; c < n; ++c) {
      if (!valid(corners[c])) {
        indices.resize(first);
        return false;
      }
    }
    for (std::size_t c = 1; c + 1 < n; ++c) indices.insert(indices.end(), {corners[0], corners[c], corners[c + 1]});
    pos += 1 + 4 * n;
  }
  material_ids.resize(material_ids.size() + (indices.size() - first) / 3, 0);
  body.seek(pos);
  return true;
}

}  // namespace

Scene load_ply(const std::string& path, PlyReader reader) {
  if (reader == PlyReader::fast)
    if (std::optional<Scene> direct = ply::load_direct(path)) return std::move(*direct);
  const std::string data = read_input_file(path, "PLY file");
  const ply::Header header = ply::read_header(path, data);
  const Format format = header.format;
  std::vector<Vec3> positions, normals;
  std::vector<std::uint32_t> indices, material_ids;
  bool with_normals = false;
  Body body(path, data, header.body, header.body_line, format);
  ply::check_counts(path, header, body.remaining());
  for (const Element& e : header.elements) {
    // An element without properties holds no bytes: nothing to read, however large its count
    // (found by fuzz_ply: a huge count here used to spin).
    if (e.props.empty()) continue;
    const ply::Fields fields = ply::fields_of(e);
    const int xi = fields.x, yi = fields.y, zi = fields.z, fi = fields.face, nxi = fields.nx, nyi = fields.ny, nzi = fields.nz;
    if (e.name == "vertex") {
      if (xi < 0 || yi < 0 || zi < 0) throw Error(path, e.line, "the vertex element lacks x, y or z");
      for (const int k : {xi, yi, zi})
        if (e.props[static_cast<std::size_t>(k)].list)
          throw Error(path, e.line, "vertex property '" + e.props[static_cast<std::size_t>(k)].name + "' is a list, not a number");
      reserve_huge(positions, e.count);
      with_normals = fields.normals();  // vertex normals: smooth shading
      if (with_normals) reserve_huge(normals, e.count);
    }
    if (reader == PlyReader::fast && format != Format::Ascii &&
        (format == Format::Little) == (std::endian::native == std::endian::little)) {
      const unsigned threads = std::max(1u, std::thread::hardware_concurrency());
      if (e.name == "vertex" && fast_vertices(path, e, body, fields, with_normals, positions, normals, threads)) continue;
      if (fast_faces(path, e, fields, body, positions.size(), indices, material_ids, threads)) continue;
    }
    std::vector<std::uint32_t> corners;
    for (std::size_t r = 0; r < e.count; ++r) {
      if ((r & 0xffff) == 0) check_interrupt(path);
      Vec3 p, nv;
      for (std::size_t k = 0; k < e.props.size(); ++k) {
        const Property& prop = e.props[k];
        if (prop.list) {
          const double n = body.read(prop.count_type, "a list length");
          if (!(n >= 0) || n > 1e6 || n != std::floor(n)) {  // a float count of 3.7 is no count (binary too)
            char len[32];
            std::snprintf(len, sizeof len, "%g", n);
            body.fail(e.name + " " + std::to_string(r) + ": list length " + len +
                      (n > 1e6 ? " is larger than 1000000" : n < 0 ? " is negative" : !std::isnan(n) ? " is not a whole number" : " is not a number"));
          }
          corners.clear();
          for (long c = 0; c < static_cast<long>(n); ++c) {
            const double v = body.read(prop.type, "a list item");
            if (static_cast<int>(k) == fi) {
              if (!(v >= 0) || v >= static_cast<double>(positions.size()) || v != std::floor(v)) {
                // %g, not a cast: a huge or NaN index must not reach an integer conversion (found by fuzz_ply).
                char idx[32];
                std::snprintf(idx, sizeof idx, "%.15g", v);
                body.fail("face " + std::to_string(r) + " refers to vertex " + idx + " of " + std::to_string(positions.size()));
              }
              corners.push_back(static_cast<std::uint32_t>(v));
            }
          }
          if (static_cast<int>(k) == fi) {
            if (corners.size() < 3) body.fail("face " + std::to_string(r) + " has fewer than 3 vertices");
            for (std::size_t c = 1; c + 1 < corners.size(); ++c) {
              indices.insert(indices.end(), {corners[0], corners[c], corners[c + 1]});
              material_ids.push_back(0);
            }
          }
        } else {
          const double v = body.read(prop.type, e.name == "vertex" ? "a vertex property" : "a property");
          if (e.name == "vertex") {
            if (static_cast<int>(k) == xi || static_cast<int>(k) == yi || static_cast<int>(k) == zi) {
              // Positions are checked; normals (nx ny nz) are read as they are (a bad
              // one shades flat) and other properties (colours) are not read.
              if (!std::isfinite(v)) body.fail("vertex " + std::to_string(r) + " has a non-finite coordinate");
              // Checked as stored: 1e39 is a finite double but no finite float.
              if (std::fabs(v) > static_cast<double>(std::numeric_limits<float>::max()))
                body.fail("vertex " + std::to_string(r) + " has a coordinate beyond the float range (+-3.4e38)");
              const auto f = static_cast<float>(v);
              if (static_cast<int>(k) == xi) p.x = f;
              if (static_cast<int>(k) == yi) p.y = f;
              if (static_cast<int>(k) == zi) p.z = f;
            } else if (with_normals && (static_cast<int>(k) == nxi || static_cast<int>(k) == nyi || static_cast<int>(k) == nzi)) {
              const float f = std::fabs(v) <= static_cast<double>(std::numeric_limits<float>::max()) ? static_cast<float>(v) : 0.0f;
              if (static_cast<int>(k) == nxi) nv.x = f;
              if (static_cast<int>(k) == nyi) nv.y = f;
              if (static_cast<int>(k) == nzi) nv.z = f;
            }
          }
        }
      }
      if (e.name == "vertex") {
        positions.push_back(p);
        if (with_normals) normals.push_back(nv);
      }
    }
  }
  body.expect_end();
  if (!with_normals) normals.clear();
  return ply::make_scene(path, std::move(positions), std::move(normals), std::move(indices), std::move(material_ids));
}

}  // namespace atracer
