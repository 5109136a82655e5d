#include "atracer/scene/ply_loader.h"

#include <algorithm>
#include <atomic>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <fstream>
#include <sstream>
#include <thread>

#include "atracer/util/aligned.h"
#include "atracer/util/error.h"
#include "atracer/util/file_io.h"
#include "atracer/util/memory.h"
#include "atracer/util/parallel.h"
#include "atracer/util/parse.h"

namespace atracer {
namespace {

enum class Type { I8, U8, I16, U16, I32, U32, F32, F64 };

int size_of(Type t) {
  switch (t) {
    case Type::I8: case Type::U8: return 1;
    case Type::I16: case Type::U16: return 2;
    case Type::I32: case Type::U32: case Type::F32: return 4;
    default: return 8;
  }
}

bool parse_type(const std::string& s, Type& t) {
  static const std::pair<const char*, Type> names[] = {
      {"char", Type::I8}, {"int8", Type::I8}, {"uchar", Type::U8}, {"uint8", Type::U8},
      {"short", Type::I16}, {"int16", Type::I16}, {"ushort", Type::U16}, {"uint16", Type::U16},
      {"int", Type::I32}, {"int32", Type::I32}, {"uint", Type::U32}, {"uint32", Type::U32},
      {"float", Type::F32}, {"float32", Type::F32}, {"double", Type::F64}, {"float64", Type::F64}};
  for (const auto& [n, v] : names)
    if (s == n) { t = v; return true; }
  return false;
}

struct Property {
  std::string name;
  Type type = Type::F32;
  bool list = false;
  Type count_type = Type::U8;
};

struct Element {
  std::string name;
  std::size_t count = 0;
  std::vector<Property> props;
  std::size_t line = 0;  ///< Header line of its 'element' keyword.
};

enum class Format { Ascii, Little, Big };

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

/// The binary fast paths (issue 46's 1 GB/s): whole elements of the common
/// layouts read straight from the bytes, in the host's byte order. Each
/// returns false, having read nothing, where its element is not of its
/// layout or holds anything the generic reader reports (a non-finite
/// coordinate, a bad index, too few bytes); the generic reader then reads
/// the element and names what is wrong.

/// A vertex element of scalars only, x, y and z (and nx, ny, nz if read) floats.
bool fast_vertices(const std::string& path, const Element& e, Body& body, int xi, int yi, int zi, bool with_normals, int nxi,
                   int nyi, int nzi, std::vector<Vec3>& positions, std::vector<Vec3>& normals, unsigned threads) {
  std::vector<std::size_t> offset(e.props.size());
  std::size_t stride = 0;
  for (std::size_t k = 0; k < e.props.size(); ++k) {
    if (e.props[k].list) return false;
    offset[k] = stride;
    stride += static_cast<std::size_t>(size_of(e.props[k].type));
  }
  auto is_float = [&](int k) { return e.props[static_cast<std::size_t>(k)].type == Type::F32; };
  if (!is_float(xi) || !is_float(yi) || !is_float(zi) || (with_normals && (!is_float(nxi) || !is_float(nyi) || !is_float(nzi))))
    return false;
  if (stride == 0 || e.count > body.remaining() / stride) return false;
  const char* const bytes = body.data().data() + body.position();
  const std::size_t first = positions.size();
  reserve_huge(positions, first + e.count);
  positions.resize(first + e.count);
  if (with_normals) {
    reserve_huge(normals, first + e.count);
    normals.resize(first + e.count);
  }
  auto at = [&](const char* rec, int k) {
    float v;
    std::memcpy(&v, rec + offset[static_cast<std::size_t>(k)], sizeof v);
    return v;
  };
  std::atomic<bool> bad{false};
  parallel_chunks(e.count, threads, [&](std::size_t begin, std::size_t end) {
    check_interrupt(path);
    for (std::size_t r = begin; r < end; ++r) {
      const char* rec = bytes + r * stride;
      const Vec3 p{at(rec, xi), at(rec, yi), at(rec, zi)};
      if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) bad = true;
      positions[first + r] = p;
      // As the generic reader keeps them: a normal's non-finite coordinate is 0.
      auto finite_or_0 = [](float v) { return std::isfinite(v) ? v : 0.0f; };
      if (with_normals) normals[first + r] = {finite_or_0(at(rec, nxi)), finite_or_0(at(rec, nyi)), finite_or_0(at(rec, nzi))};
    }
  }, 65536);
  if (bad) {
    positions.resize(first);
    if (with_normals) normals.resize(first);
    return false;
  }
  body.seek(body.position() + e.count * stride);
  return true;
}

/// An element of one property, a list of vertex indices with a uchar count
/// and int or uint items: each face fanned as the generic reader fans it.
bool fast_faces(const std::string& path, const Element& e, Body& body, std::size_t vertices, std::vector<std::uint32_t>& indices,
                std::vector<std::uint32_t>& material_ids, unsigned threads) {
  if (e.props.size() != 1 || !e.props[0].list || e.props[0].count_type != Type::U8 ||
      (e.props[0].type != Type::I32 && e.props[0].type != Type::U32))
    return false;
  const bool is_signed = e.props[0].type == Type::I32;
  const std::string& data = body.data();
  const std::size_t first = indices.size();
  std::size_t pos = body.position();
  auto valid = [&](std::uint32_t v) { return !(is_signed && static_cast<std::int32_t>(v) < 0) && v < vertices; };
  // All triangles (the common case): records of 13 bytes, read in parallel.
  constexpr std::size_t kTri = 13;
  bool triangles = e.count <= body.remaining() / kTri;
  for (std::size_t r = 0; triangles && r < e.count; ++r) triangles = data[pos + r * kTri] == 3;
  if (triangles) {
    reserve_huge(indices, first + 3 * e.count);
    indices.resize(first + 3 * e.count);
    std::atomic<bool> bad{false};
    parallel_chunks(e.count, threads, [&](std::size_t begin, std::size_t end) {
      check_interrupt(path);
      for (std::size_t r = begin; r < end; ++r) {
        std::uint32_t* out = indices.data() + first + 3 * r;
        std::memcpy(out, data.data() + pos + r * kTri + 1, 12);
        if (!valid(out[0]) || !valid(out[1]) || !valid(out[2])) bad = true;
      }
    }, 65536);
    if (bad) {
      indices.resize(first);
      return false;
    }
    reserve_huge(material_ids, material_ids.size() + e.count);
    material_ids.resize(material_ids.size() + e.count, 0);
    body.seek(pos + e.count * kTri);
    return true;
  }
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
  const std::string data = read_input_file(path, "PLY file");

  // Header, line by line.
  std::size_t pos = 0, line = 0;
  auto next_line = [&](std::string& out) {
    if (pos >= data.size()) return false;
    std::size_t e = data.find('\n', pos);
    if (e == std::string::npos) e = data.size();
    out = data.substr(pos, e - pos);
    if (!out.empty() && out.back() == '\r') out.pop_back();
    pos = e < data.size() ? e + 1 : data.size();  // a last line without '\n' ends at the end, not past it
    ++line;
    return true;
  };
  std::string l;
  if (!next_line(l) || l != "ply") throw Error(path, 1, "not a PLY file (the first line must be 'ply')");
  Format format = Format::Ascii;
  bool have_format = false;
  std::vector<Element> elements;
  for (;;) {
    if (!next_line(l)) throw Error(path, line, "the header has no 'end_header'");
    std::istringstream ls(l);
    std::string kw;
    ls >> kw;
    if (kw.empty() || kw == "comment" || kw == "obj_info") continue;
    if (kw == "end_header") break;
    if (kw == "format") {
      std::string f, version;
      ls >> f >> version;
      if (f == "ascii") format = Format::Ascii;
      else if (f == "binary_little_endian") format = Format::Little;
      else if (f == "binary_big_endian") format = Format::Big;
      else throw Error(path, line, "unknown format '" + f + "'");
      have_format = true;
    } else if (kw == "element") {
      Element e;
      std::string count, extra;
      ls >> e.name >> count >> extra;
      unsigned long long n = 0;
      const auto [ptr, ec] = std::from_chars(count.data(), count.data() + count.size(), n);
      if (e.name.empty() || count.empty() || ec != std::errc() || ptr != count.data() + count.size() || !extra.empty())
        throw Error(path, line, "expected 'element NAME COUNT' with a whole-number count");
      e.count = static_cast<std::size_t>(n);
      e.line = line;
      elements.push_back(e);
    } else if (kw == "property") {
      if (elements.empty()) throw Error(path, line, "property before any element");
      Property p;
      std::string t;
      ls >> t;
      if (t == "list") {
        std::string ct, it;
        ls >> ct >> it >> p.name;
        if (!parse_type(ct, p.count_type) || !parse_type(it, p.type) || p.name.empty())
          throw Error(path, line, "expected 'property list COUNT_TYPE ITEM_TYPE NAME'");
        p.list = true;
      } else {
        ls >> p.name;
        if (!parse_type(t, p.type) || p.name.empty()) throw Error(path, line, "unknown property type '" + t + "'");
      }
      elements.back().props.push_back(p);
    } else {
      throw Error(path, line, "unknown header keyword '" + kw + "'");
    }
  }
  if (!have_format) throw Error(path, line, "the header has no 'format' line");

  Scene scene;
  scene.name = path;
  std::vector<Vec3> positions, normals;
  bool with_normals = false;
  Body body(path, data, pos, line + 1, format);  // the body starts on the line after end_header
  // Before allocating anything: all the counts together must fit the file, and
  // the scene they describe must fit this machine's memory.
  {
    std::size_t need = 0, vertices = 0, faces = 0;
    for (const Element& e : elements) {
      if (e.props.empty()) continue;
      // Each record needs at least one byte (binary) or two characters (ASCII) per property.
      std::size_t min_record = 0;
      for (const Property& p : e.props) min_record += static_cast<std::size_t>(size_of(p.list ? p.count_type : p.type));
      if (format == Format::Ascii) min_record = 2 * e.props.size();
      if (e.count > (body.remaining() - need) / min_record)
        throw Error(path, e.line, "element '" + e.name + "' count " + std::to_string(e.count) +
                                      " is larger than the file could hold");
      need += e.count * min_record;
      if (e.name == "vertex") vertices = e.count;
      if (e.name == "face") faces = e.count;
    }
    require_memory(scene_memory_estimate(vertices, faces, 1),
                   "a scene of " + std::to_string(vertices) + " vertices and " + std::to_string(faces) + " faces", path);
  }
  for (const Element& e : elements) {
    // An element without properties holds no bytes: nothing to read, however large its count
    // (found by fuzz_ply: a huge count here used to spin).
    if (e.props.empty()) continue;
    int xi = -1, yi = -1, zi = -1, fi = -1, nxi = -1, nyi = -1, nzi = -1;
    for (std::size_t k = 0; k < e.props.size(); ++k) {
      const std::string& n = e.props[k].name;
      if (!e.props[k].list && n == "nx") nxi = static_cast<int>(k);
      if (!e.props[k].list && n == "ny") nyi = static_cast<int>(k);
      if (!e.props[k].list && n == "nz") nzi = static_cast<int>(k);
      if (n == "x") xi = static_cast<int>(k);
      if (n == "y") yi = static_cast<int>(k);
      if (n == "z") zi = static_cast<int>(k);
      if (e.props[k].list && (n == "vertex_indices" || n == "vertex_index")) fi = static_cast<int>(k);
    }
    if (e.name == "vertex") {
      if (xi < 0 || yi < 0 || zi < 0) throw Error(path, e.line, "the vertex element lacks x, y or z");
      for (const int k : {xi, yi, zi})
        if (e.props[static_cast<std::size_t>(k)].list)
          throw Error(path, e.line, "vertex property '" + e.props[static_cast<std::size_t>(k)].name + "' is a list, not a number");
      reserve_huge(positions, e.count);
      with_normals = nxi >= 0 && nyi >= 0 && nzi >= 0;  // vertex normals: smooth shading
      if (with_normals) reserve_huge(normals, e.count);
    }
    if (reader == PlyReader::fast && format != Format::Ascii &&
        (format == Format::Little) == (std::endian::native == std::endian::little)) {
      const unsigned threads = std::max(1u, std::thread::hardware_concurrency());
      if (e.name == "vertex" && fast_vertices(path, e, body, xi, yi, zi, with_normals, nxi, nyi, nzi, positions, normals, threads)) continue;
      if (fi == 0 && fast_faces(path, e, body, positions.size(), scene.indices, scene.material_ids, threads)) continue;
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
              scene.indices.insert(scene.indices.end(), {corners[0], corners[c], corners[c + 1]});
              scene.material_ids.push_back(0);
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
  if (scene.indices.empty()) throw Error(path, 0, "no faces: the file holds no triangles");
  scene.vertex_count = positions.size();
  scene.materials.emplace_back();
  if (with_normals) scene.normal_indices = scene.indices;  // one normal per vertex
  scene.frames = StoredFrames::one(std::move(positions), std::move(normals));
  scene.validate();
  return scene;
}

}  // namespace atracer
