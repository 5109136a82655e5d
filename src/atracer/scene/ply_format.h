#pragma once
/// \file The PLY loader's pieces (internal; ply_loader.cpp and
/// ply_direct.cpp): the header, the checks of its counts, and the fast
/// paths' record layouts and unpacking, which both the in-memory reader and
/// the direct one (which reads the body straight into the scene's arrays)
/// use.
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "atracer/core/vec.h"
#include "atracer/scene/scene.h"

namespace atracer::ply {

enum class Type { I8, U8, I16, U16, I32, U32, F32, F64 };
constexpr int size_of(Type t) {
  switch (t) {
    case Type::I8: case Type::U8: return 1;
    case Type::I16: case Type::U16: return 2;
    case Type::I32: case Type::U32: case Type::F32: return 4;
    default: return 8;
  }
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

struct Header {
  Format format = Format::Ascii;
  std::vector<Element> elements;
  std::size_t body = 0;       ///< The body's first byte.
  std::size_t body_line = 0;  ///< And its line (the one after end_header).
};

/// The header at the start of `data` (the file at `path`, for messages);
/// throws Error naming the line of what is wrong.
Header read_header(const std::string& path, std::string_view data);

/// Before anything is allocated: all the counts together must fit the body's
/// `body_bytes`, and the scene they describe this machine's memory. Throws Error.
void check_counts(const std::string& path, const Header& h, std::size_t body_bytes);

/// Where an element's properties of interest are (-1: absent): x y z, the
/// vertex index list, nx ny nz.
struct Fields {
  int x = -1, y = -1, z = -1, face = -1, nx = -1, ny = -1, nz = -1;
  bool normals() const { return nx >= 0 && ny >= 0 && nz >= 0; }
};
Fields fields_of(const Element& e);

/// A vertex element the fast paths read: scalars only, x y z (and nx ny nz
/// if read) floats; each field's byte offset in a record of `stride`.
struct VertexLayout {
  std::size_t stride = 0, x = 0, y = 0, z = 0, nx = 0, ny = 0, nz = 0;
  bool normals = false;
};
std::optional<VertexLayout> vertex_layout(const Element& e, const Fields& f, bool with_normals);

/// Room for `count` more vertices at the end of positions (and of normals,
/// with normals), as huge pages; returns the first's index.
std::size_t grow_vertices(std::vector<Vec3>& positions, std::vector<Vec3>& normals, std::size_t count, bool with_normals);

/// Records [0, n) at `bytes` (host byte order) into pos and, with normals,
/// nrm, as the generic reader keeps them (a normal's non-finite coordinate
/// is 0); false where a position is not finite.
bool unpack_vertices(const VertexLayout& l, const char* bytes, std::size_t n, Vec3* pos, Vec3* nrm);

/// A face element the fast paths read: one property, a list of vertex
/// indices with a uchar count and int or uint items. Its triangles are
/// records of kTriangleBytes.
std::optional<bool> face_is_signed(const Element& e, const Fields& f);
inline constexpr std::size_t kTriangleBytes = 13;

/// n triangle records at `bytes` into out (3 an record); false where one is
/// not a triangle or an index is not one of the `vertices`.
bool unpack_triangles(const char* bytes, std::size_t n, bool is_signed, std::size_t vertices, std::uint32_t* out);

/// The scene of the arrays read (normals empty, or one per position).
Scene make_scene(const std::string& path, std::vector<Vec3> positions, std::vector<Vec3> normals,
                 std::vector<std::uint32_t> indices, std::vector<std::uint32_t> material_ids);

/// The whole load straight from the file into the arrays, without a copy of
/// the file (ply_direct.cpp), where every element is of the fast paths'
/// layouts, the body binary in the host's byte order and all of it valid;
/// nullopt otherwise (the caller then reads the file as a whole, and names
/// what is wrong, or that the file cannot be opened). Throws only Interrupted.
std::optional<Scene> load_direct(const std::string& path);

}  // namespace atracer::ply
