#include "atracer/scene/ply_format.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstring>
#include <sstream>
#include <utility>

#include "atracer/util/aligned.h"
#include "atracer/util/error.h"
#include "atracer/util/memory.h"

namespace atracer::ply {
namespace {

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

float read_float(const char* p) {
  float v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

}  // namespace

Header read_header(const std::string& path, std::string_view data) {
  Header h;
  std::size_t pos = 0, line = 0;
  auto next_line = [&](std::string& out) {
    if (pos >= data.size()) return false;
    std::size_t e = data.find('\n', pos);
    if (e == std::string_view::npos) e = data.size();
    out = std::string(data.substr(pos, e - pos));
    if (!out.empty() && out.back() == '\r') out.pop_back();
    pos = e < data.size() ? e + 1 : data.size();  // a last line without '\n' ends at the end, not past it
    ++line;
    return true;
  };
  std::string l;
  if (!next_line(l) || l != "ply") throw Error(path, 1, "not a PLY file (the first line must be 'ply')");
  bool have_format = false;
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
      if (f == "ascii") h.format = Format::Ascii;
      else if (f == "binary_little_endian") h.format = Format::Little;
      else if (f == "binary_big_endian") h.format = Format::Big;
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
      h.elements.push_back(e);
    } else if (kw == "property") {
      if (h.elements.empty()) throw Error(path, line, "property before any element");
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
      h.elements.back().props.push_back(p);
    } else {
      throw Error(path, line, "unknown header keyword '" + kw + "'");
    }
  }
  if (!have_format) throw Error(path, line, "the header has no 'format' line");
  h.body = pos;
  h.body_line = line + 1;
  return h;
}

void check_counts(const std::string& path, const Header& h, std::size_t body_bytes) {
  std::size_t need = 0, vertices = 0, faces = 0;
  for (const Element& e : h.elements) {
    if (e.props.empty()) continue;
    // Each record needs at least one byte (binary) or two characters (ASCII) per property.
    std::size_t min_record = 0;
    for (const Property& p : e.props) min_record += static_cast<std::size_t>(size_of(p.list ? p.count_type : p.type));
    if (h.format == Format::Ascii) min_record = 2 * e.props.size();
    min_record = std::max<std::size_t>(min_record, 1);  // (it is: every property has a byte)
    if (e.count > (body_bytes - need) / min_record)
      throw Error(path, e.line, "element '" + e.name + "' count " + std::to_string(e.count) + " is larger than the file could hold");
    need += e.count * min_record;
    if (e.name == "vertex") vertices = e.count;
    if (e.name == "face") faces = e.count;
  }
  require_memory(scene_memory_estimate(vertices, faces, 1),
                 "a scene of " + std::to_string(vertices) + " vertices and " + std::to_string(faces) + " faces", path);
}

Fields fields_of(const Element& e) {
  Fields f;
  for (std::size_t k = 0; k < e.props.size(); ++k) {
    const std::string& n = e.props[k].name;
    const int i = static_cast<int>(k);
    if (!e.props[k].list && n == "nx") f.nx = i;
    if (!e.props[k].list && n == "ny") f.ny = i;
    if (!e.props[k].list && n == "nz") f.nz = i;
    if (n == "x") f.x = i;
    if (n == "y") f.y = i;
    if (n == "z") f.z = i;
    if (e.props[k].list && (n == "vertex_indices" || n == "vertex_index")) f.face = i;
  }
  return f;
}

std::optional<VertexLayout> vertex_layout(const Element& e, const Fields& f, bool with_normals) {
  std::vector<std::size_t> offset(e.props.size());
  VertexLayout l;
  for (std::size_t k = 0; k < e.props.size(); ++k) {
    if (e.props[k].list) return std::nullopt;
    offset[k] = l.stride;
    l.stride += static_cast<std::size_t>(size_of(e.props[k].type));
  }
  auto is_float = [&](int k) { return k >= 0 && e.props[static_cast<std::size_t>(k)].type == Type::F32; };
  if (!is_float(f.x) || !is_float(f.y) || !is_float(f.z) || (with_normals && (!is_float(f.nx) || !is_float(f.ny) || !is_float(f.nz))))
    return std::nullopt;
  auto at = [&](int k) { return offset[static_cast<std::size_t>(k)]; };
  l.x = at(f.x);
  l.y = at(f.y);
  l.z = at(f.z);
  l.normals = with_normals;
  if (with_normals) {
    l.nx = at(f.nx);
    l.ny = at(f.ny);
    l.nz = at(f.nz);
  }
  return l;
}

std::size_t grow_vertices(std::vector<Vec3>& positions, std::vector<Vec3>& normals, std::size_t count, bool with_normals) {
  const std::size_t first = positions.size();
  reserve_filled(positions, first + count);
  positions.resize(first + count);
  if (with_normals) {
    reserve_filled(normals, first + count);
    normals.resize(first + count);
  }
  return first;
}

bool unpack_vertices(const VertexLayout& l, const char* bytes, std::size_t n, Vec3* pos, Vec3* nrm) {
  bool ok = true;
  auto finite_or_0 = [](float v) { return std::isfinite(v) ? v : 0.0f; };
  for (std::size_t r = 0; r < n; ++r) {
    const char* rec = bytes + r * l.stride;
    const Vec3 p{read_float(rec + l.x), read_float(rec + l.y), read_float(rec + l.z)};
    ok &= std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z);
    pos[r] = p;
    if (l.normals) nrm[r] = {finite_or_0(read_float(rec + l.nx)), finite_or_0(read_float(rec + l.ny)), finite_or_0(read_float(rec + l.nz))};
  }
  return ok;
}

std::optional<bool> face_is_signed(const Element& e, const Fields& f) {
  if (f.face != 0 || e.props.size() != 1 || e.props[0].count_type != Type::U8 ||
      (e.props[0].type != Type::I32 && e.props[0].type != Type::U32))
    return std::nullopt;
  return e.props[0].type == Type::I32;
}

bool unpack_triangles(const char* bytes, std::size_t n, bool is_signed, std::size_t vertices, std::uint32_t* out) {
  bool ok = true;
  auto valid = [&](std::uint32_t v) { return !(is_signed && static_cast<std::int32_t>(v) < 0) && v < vertices; };
  for (std::size_t r = 0; r < n; ++r) {
    const char* rec = bytes + r * kTriangleBytes;
    std::memcpy(out + 3 * r, rec + 1, 12);
    ok &= rec[0] == 3 && valid(out[3 * r]) && valid(out[3 * r + 1]) && valid(out[3 * r + 2]);
  }
  return ok;
}

Scene make_scene(const std::string& path, std::vector<Vec3> positions, std::vector<Vec3> normals,
                 std::vector<std::uint32_t> indices, std::vector<std::uint32_t> material_ids) {
  if (indices.empty()) throw Error(path, 0, "no faces: the file holds no triangles");
  Scene scene;
  scene.name = path;
  scene.vertex_count = positions.size();
  scene.indices = std::move(indices);
  scene.material_ids = std::move(material_ids);
  scene.materials.emplace_back();
  if (!normals.empty()) scene.normal_indices = scene.indices;  // one normal per vertex
  scene.frames = StoredFrames::one(std::move(positions), std::move(normals));
  scene.validate();
  return scene;
}

}  // namespace atracer::ply
