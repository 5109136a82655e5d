#include "atracer/scene/obj_file.h"

#include <algorithm>
#include <charconv>
#include <climits>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>
#include <string_view>

#include "atracer/core/ray.h"
#include "atracer/util/error.h"
#include "atracer/util/file_io.h"
#include "atracer/util/parse.h"
#include "atracer/util/fs.h"
#include "atracer/util/memory.h"

namespace fs = std::filesystem;
namespace atracer {
namespace {

/// tinyobjloader keeps a face's corner count in an unsigned char: the
/// prepass fans larger polygons into triangles itself (same fan as
/// triangulate(): corners 0, k, k+1), so nothing is silently dropped.
constexpr std::size_t kMaxTinyobjCorners = 255;

/// The checks tinyobjloader does not make, with line numbers, plus the
/// rewrite of `fo` to `f`. tinyobjloader then parses the rewritten text.
class ObjPrepass {
 public:
  ObjPrepass(const std::string& path, std::string& text) : path_(path) { run(text); }
  std::size_t faces() const { return faces_; }

 private:
  /// End of the line starting at pos: tinyobjloader ends lines at '\n', at
  /// '\r\n' and at a lone '\r', so the checks here must see the same lines.
  static std::size_t line_end(const std::string& text, std::size_t pos, std::size_t& next) {
    const std::size_t end = text.find_first_of("\r\n", pos);
    if (end == std::string::npos) { next = text.size(); return text.size(); }
    next = end + 1;
    if (text[end] == '\r' && next < text.size() && text[next] == '\n') ++next;
    return end;
  }

  void run(std::string& text) {
    if (const std::size_t nul = text.find('\0'); nul != std::string::npos)
      throw Error(path_, static_cast<std::size_t>(std::count(text.begin(), text.begin() + static_cast<long>(nul), '\n')) + 1,
                  "byte " + std::to_string(nul) + " is NUL: not a text OBJ file");
    std::size_t line_no = 0;
    std::size_t pos = 0;
    while (pos < text.size()) {
      std::size_t next = 0;
      const std::size_t end = line_end(text, pos, next);
      ++line_no;
      if ((line_no & 0xffff) == 0) check_interrupt(path_);
      line(text, pos, end, line_no);
      pos = next;
    }
    if (!big_faces_.empty()) fan_big_faces(text);
    for (const auto& [line, index] : vertex_refs_)
      if (index > vertices_)
        throw Error(path_, line, "face refers to vertex " + std::to_string(index) + " but the file defines only " +
                                     std::to_string(vertices_) + " vertices");
    for (const auto& [line, index] : normal_refs_)
      if (index > normals_)
        throw Error(path_, line, "face refers to normal " + std::to_string(index) + " but the file defines only " +
                                     std::to_string(normals_));
    for (const auto& [line, index] : texcoord_refs_)
      if (index > texcoords_)
        throw Error(path_, line, "face refers to texture coordinate " + std::to_string(index) +
                                     " but the file defines only " + std::to_string(texcoords_));
    if (faces_ == 0) throw Error(path_, 0, "no faces: the file holds no triangles");
  }

  static bool is_space(char c) { return c == ' ' || c == '\t' || c == '\r'; }

  void line(std::string& text, std::size_t b, std::size_t e, std::size_t no) {
    while (b < e && is_space(text[b])) ++b;
    std::size_t k = b;
    while (k < e && !is_space(text[k])) ++k;
    const std::string_view key(text.data() + b, k - b);
    if (key == "fo") {
      text[b + 1] = ' ';  // Obsolete face keyword: same meaning as "f".
      face(text, k, e, no);
    } else if (key == "f") {
      face(text, k, e, no);
    } else if (key == "v") {
      vertex(text, k, e, no);
    } else if (key == "vt") {
      ++texcoords_;
    } else if (key == "vn") {
      ++normals_;
    }
  }

  void vertex(const std::string& text, std::size_t b, std::size_t e, std::size_t no) {
    int n = 0;
    while (b < e && n < 3) {
      while (b < e && is_space(text[b])) ++b;
      if (b >= e) break;
      std::size_t k = b;
      while (k < e && !is_space(text[k])) ++k;
      const std::string tok(text, b, k - b);
      char* endp = nullptr;
      const float value = std::strtof(tok.c_str(), &endp);
      if (endp == tok.c_str() || *endp != '\0')
        throw Error(path_, no, "vertex coordinate " + quote_token(tok) + " is not a number");
      if (!std::isfinite(value)) throw Error(path_, no, "vertex coordinate " + quote_token(tok) + " is not finite");
      ++n;
      b = k;
    }
    if (n < 3) throw Error(path_, no, "vertex needs 3 coordinates, found " + std::to_string(n));
    vertex_lines_.push_back(no);
    ++vertices_;
  }

  /// The first '/' in text[b, e), or e: searching only the corner keeps loading linear.
  static std::size_t find_slash(const std::string& text, std::size_t b, std::size_t e) {
    const void* p = std::memchr(text.data() + b, '/', e - b);
    return p ? static_cast<std::size_t>(static_cast<const char*>(p) - text.data()) : e;
  }

  void face(const std::string& text, std::size_t b, std::size_t e, std::size_t no) {
    const std::size_t corners_begin = b;
    std::size_t corners = 0;
    while (b < e) {
      while (b < e && is_space(text[b])) ++b;
      if (b >= e) break;
      std::size_t k = b;
      while (k < e && !is_space(text[k])) ++k;
      const std::size_t slash = find_slash(text, b, k);
      if (slash == b)
        throw Error(path_, no, "face corner " + quote_token(std::string_view(text).substr(b, k - b)) +
                                   " does not start with a vertex index");
      check_index(text, b, slash, no, "vertex", vertices_, vertex_refs_);
      // v, v/vt, v/vt/vn or v//vn, nothing else (tinyobjloader's own message for "1/" or
      // "1/1/1/1" names no line): each index that is given is checked.
      if (slash < k) {
        const std::size_t t_end = find_slash(text, slash + 1, k);
        const std::size_t n_end = t_end < k ? find_slash(text, t_end + 1, k) : k;
        const bool well_formed = (t_end == k && t_end > slash + 1) ||                       // v/vt
                                 (t_end < k && n_end == k && n_end > t_end + 1);           // v/vt/vn, v//vn
        if (!well_formed)
          throw Error(path_, no, "face corner " + quote_token(std::string_view(text).substr(b, k - b)) +
                                     " is not v, v/vt, v/vt/vn or v//vn");
        if (t_end > slash + 1) check_index(text, slash + 1, t_end, no, "texture-coordinate", texcoords_, texcoord_refs_);
        if (t_end < k) check_index(text, t_end + 1, k, no, "normal", normals_, normal_refs_);
      }
      ++corners;
      b = k;
    }
    if (corners < 3) throw Error(path_, no, "face needs at least 3 vertices, found " + std::to_string(corners));
    if (corners > kMaxTinyobjCorners) big_faces_.emplace_back(corners_begin, e);
    ++faces_;
  }

  /// Rewrites each face of more than 255 corners as its fan of triangles,
  /// one 'f' line each, in place of the face (the other lines stay as they are).
  /// big_faces_ holds each face's corners: from just after its keyword to the line end.
  void fan_big_faces(std::string& text) const {
    std::string out;
    out.reserve(text.size() + text.size() / 2);
    std::size_t copied = 0;
    for (const auto& [b, e] : big_faces_) {
      out.append(text, copied, b - copied);
      std::vector<std::string_view> corners;
      std::size_t p = b;  // just after the keyword, which stays in place for the first triangle
      while (p < e) {
        while (p < e && is_space(text[p])) ++p;
        if (p >= e) break;
        std::size_t k = p;
        while (k < e && !is_space(text[k])) ++k;
        corners.emplace_back(text.data() + p, k - p);
        p = k;
      }
      for (std::size_t k = 1; k + 1 < corners.size(); ++k)
        out.append(k == 1 ? " " : "\nf ").append(corners[0]).append(" ").append(corners[k]).append(" ").append(corners[k + 1]);
      copied = e;
    }
    out.append(text, copied, std::string::npos);
    text.swap(out);
  }

  /// One index of a face corner, text[b, e): a whole number, not 0, a
  /// relative one not before the first element; a positive one past the
  /// elements read so far is checked at the end of the file.
  void check_index(const std::string& text, std::size_t b, std::size_t e, std::size_t no, const char* kind,
                   std::size_t defined, std::vector<std::pair<std::size_t, std::size_t>>& forward) const {
    const std::string tok = cap_token(std::string_view(text).substr(b, e - b));
    long long index = 0;
    const auto [ptr, ec] = std::from_chars(text.data() + b, text.data() + e, index);
    if (ec == std::errc::result_out_of_range)
      throw Error(path_, no, std::string(kind) + " index " + tok + " is out of range");
    if (ec != std::errc() || ptr != text.data() + e)
      throw Error(path_, no, std::string(kind) + " index '" + tok + "' is not a whole number");
    if (index == 0) throw Error(path_, no, std::string(kind) + " index 0 is invalid (OBJ indices start at 1)");
    if (index < 0) {
      // Compared without negating: -LLONG_MIN overflows (UBSan).
      if (index < -static_cast<long long>(std::min<std::size_t>(defined, static_cast<std::size_t>(LLONG_MAX))))
        throw Error(path_, no, "relative " + std::string(kind) + " index " + tok + " reaches before the first one");
    } else if (static_cast<std::size_t>(index) > defined) {
      forward.emplace_back(no, static_cast<std::size_t>(index));
    }
  }

  const std::string& path_;
  std::size_t vertices_ = 0, texcoords_ = 0, normals_ = 0, faces_ = 0;
  std::vector<std::pair<std::size_t, std::size_t>> vertex_refs_, texcoord_refs_, normal_refs_;
  std::vector<std::pair<std::size_t, std::size_t>> big_faces_;  ///< [begin, end) of faces of > 255 corners.

 public:
  /// The line of each vertex, for errors found after tinyobjloader has parsed them.
  std::vector<std::size_t> vertex_lines_;
};

struct ObjFrame {
  tinyobj::attrib_t attrib;
  std::vector<tinyobj::shape_t> shapes;
  std::vector<tinyobj::material_t> materials;
  std::string warnings;
};

/// tinyobjloader's MaterialFileReader with atracer's file rules: only regular
/// files (an mtllib naming /dev/zero or a FIFO is an error, not a hang), read
/// through read_input_file; a missing file stays a warning, as before.
class MtlReader final : public tinyobj::MaterialReader {
 public:
  explicit MtlReader(std::string base) : base_(std::move(base)) {}
  bool operator()(const std::string& name, std::vector<tinyobj::material_t>* materials, std::map<std::string, int>* map,
                  std::string* warn, std::string* err) override {
    const fs::path p = fs::path(name).is_absolute() ? fs::path(name) : fs::path(base_) / name;
    if (!path_exists(p)) {
      if (warn) *warn += "Material file [ " + name + " ] not found in a path : " + base_ + "/\n";
      return false;
    }
    std::istringstream in(read_input_file(p.string(), "material (MTL) file"));
    tinyobj::LoadMtl(map, materials, &in, warn, err);
    return true;
  }

 private:
  std::string base_;
};

/// tinyobjloader's path: the checks (ObjPrepass), then its parse.
ObjFrame parse_obj_tinyobj(const std::string& path, std::string& text) {
  ObjPrepass check(path, text);
  ObjFrame f;
  std::istringstream in(text);
  const std::string base = fs::path(path).parent_path().string();
  MtlReader mtl_reader(base.empty() ? std::string(".") : base);
  std::string err;
  const bool ok = tinyobj::LoadObj(&f.attrib, &f.shapes, &f.materials, &f.warnings, &err, &in, &mtl_reader,
                                   /*triangulate=*/false, /*default_vcols_fallback=*/false);
  if (!ok) throw Error(path, 0, "cannot parse OBJ: " + err);
  if (!err.empty()) f.warnings += err;
  check_interrupt(path);
  // The values as stored: tinyobjloader's own number parser can make inf of what
  // strtof read as finite (v 1e-2147483649: its exponent overflows).
  for (std::size_t i = 0; i < f.attrib.vertices.size(); ++i)
    if (!std::isfinite(f.attrib.vertices[i])) {
      const std::size_t v = i / 3;
      throw Error(path, v < check.vertex_lines_.size() ? check.vertex_lines_[v] : 0,
                  "vertex " + std::to_string(v + 1) + " is not finite as read (coordinate " + std::to_string(i % 3) + ")");
    }
  return f;
}

Topology triangulate(const ObjFrame& f) {
  Topology t;
  for (const auto& shape : f.shapes) {
    const auto& mesh = shape.mesh;
    std::size_t offset = 0;
    for (std::size_t face = 0; face < mesh.num_face_vertices.size(); ++face) {
      const std::size_t n = mesh.num_face_vertices[face];
      const int mat = face < mesh.material_ids.size() ? mesh.material_ids[face] : -1;
      for (std::size_t k = 1; k + 1 < n; ++k) {
        for (std::size_t c : {std::size_t{0}, k, k + 1}) {
          const auto& idx = mesh.indices[offset + c];
          t.indices.push_back(static_cast<std::uint32_t>(idx.vertex_index));
          if (idx.texcoord_index < 0) t.has_texcoords = false;
          t.texcoord_indices.push_back(static_cast<std::uint32_t>(std::max(idx.texcoord_index, 0)));
          if (idx.normal_index >= 0) t.has_normals = true;
          t.normal_indices.push_back(idx.normal_index >= 0 ? static_cast<std::uint32_t>(idx.normal_index) : kInvalidId);
        }
        t.material_ids.push_back(static_cast<std::uint32_t>(mat + 1));  // 0 is the default material.
      }
      offset += n;
    }
  }
  if (!t.has_texcoords) t.texcoord_indices.clear();
  if (!t.has_normals) t.normal_indices.clear();
  return t;
}

}  // namespace

ObjFile read_obj_tinyobj(const std::string& path, std::string& text) {
  ObjFrame f = parse_obj_tinyobj(path, text);
  ObjFile out;
  out.topology = triangulate(f);
  out.vertices = std::move(f.attrib.vertices);
  out.normals = std::move(f.attrib.normals);
  out.texcoords = std::move(f.attrib.texcoords);
  out.materials = std::move(f.materials);
  out.warnings = std::move(f.warnings);
  return out;
}

void read_obj_materials(const std::string& path, const std::vector<std::string>& material_lines,
                        const std::vector<std::size_t>& line_numbers, ObjFile& out, std::vector<int>& usemtl_ids) {
  // The lines alone, each usemtl followed by a face, and the file's line
  // number of each (real[k] for line k + 1), for the warnings that name one.
  std::string lines = "v 0 0 0\n";
  std::vector<std::size_t> real{0};
  for (std::size_t k = 0; k < material_lines.size(); ++k) {
    const std::string& l = material_lines[k];
    lines.append(l).append("\n");
    real.push_back(line_numbers[k]);
    if (l.compare(l.find_first_not_of(" \t"), 6, "usemtl") == 0) {
      lines.append("f 1 1 1\n");
      real.push_back(0);
    }
  }
  std::istringstream in(lines);
  const std::string base = fs::path(path).parent_path().string();
  MtlReader mtl_reader(base.empty() ? std::string(".") : base);
  tinyobj::attrib_t attrib;
  std::vector<tinyobj::shape_t> shapes;
  std::string warnings, err;
  if (!tinyobj::LoadObj(&attrib, &shapes, &out.materials, &warnings, &err, &in, &mtl_reader, false, false))
    throw Error(path, 0, "cannot parse OBJ: " + err);
  // The two warnings that name a line: its number in the file.
  std::istringstream w(warnings);
  for (std::string line; std::getline(w, line);) {
    for (const std::string_view prefix : {std::string_view("Empty group name. line: "),
                                          std::string_view("Looks like empty filename for mtllib. Use default material (line ")}) {
      if (line.rfind(prefix, 0) != 0) continue;
      std::size_t k = 0;
      const char* const num = line.data() + prefix.size();
      const auto [ptr, ec] = std::from_chars(num, line.data() + line.size(), k);
      if (ec == std::errc() && k >= 1 && k <= real.size())
        line = std::string(prefix) + std::to_string(real[k - 1]) + line.substr(static_cast<std::size_t>(ptr - line.data()));
    }
    out.warnings.append(line).append("\n");
  }
  if (!err.empty()) out.warnings += err;
  for (const auto& shape : shapes)
    for (const int m : shape.mesh.material_ids) usemtl_ids.push_back(m);
}

}  // namespace atracer
