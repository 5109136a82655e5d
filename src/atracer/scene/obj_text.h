#pragma once
/// \file The OBJ loader's fast path (issue 46): an OBJ text's positions,
/// texture coordinates, normals and faces read in parallel chunks, each
/// number as tinyobjloader reads it (its parser, tryParseDouble, ported:
/// the loads stay byte-for-byte those of tinyobjloader), or nothing where
/// the text holds anything that this path does not read exactly as
/// tinyobjloader and the loader's checks do. The loader then takes the
/// tinyobjloader path, with every check and message it has.
///
/// What the fast path reads: `v` (three numbers, the rest of the line
/// ignored), `vt` (two), `vn` (three), `f` and `fo` (3 to 255 corners v, v/vt,
/// v/vt/vn or v//vn, each index a positive whole number of at most 9 digits
/// that the file defines), `usemtl` and `mtllib` (kept as lines for
/// tinyobjloader, which reads the materials), `g` (one without a name too,
/// kept for tinyobjloader's warning), `o`, `s`,
/// comments and blank lines; a number is [+-]digits[.digits][e[+-]digits]
/// (at most 4 exponent digits) whose float is finite and at most 1e38 in
/// size. Anything else (relative indices, other keywords, a lone CR, a NUL
/// byte, ...) sends the file to tinyobjloader.
///
/// Why not a packaged parser: tinyobjloader is the one Debian packages, and
/// it reads a line at a time through a std::istream into growing vectors on
/// one thread (26-29 MB/s on a 265 MB file); its faster rapidobj and
/// fast_obj are not packaged, and their numbers differ from tinyobjloader's
/// in the last bit, which would change every load.
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace atracer {

/// One OBJ file's contents in tinyobjloader's layout (attrib_t), its faces
/// fanned into triangles in file order as the loader fans tinyobjloader's.
struct ObjText {
  std::vector<float> vertices, texcoords, normals;  ///< 3, 2 and 3 numbers a `v`, `vt` and `vn` line.
  /// 3 a triangle, 0-based: vertex, texture coordinate (empty unless every
  /// corner has one) and normal indices (empty unless some corner has one;
  /// kInvalidId where a corner has none).
  std::vector<std::uint32_t> indices, texcoord_indices, normal_indices;
  bool has_texcoords = true, has_normals = false;
  /// Per triangle: the `usemtl` line in effect, its number among the usemtl lines from 1 (0: none yet).
  std::vector<std::uint32_t> usemtl;
  /// The lines tinyobjloader reads for the fast path, verbatim (line ends
  /// removed), in file order: `mtllib`, `usemtl`, and `g` without a name
  /// (which it warns of); and each one's line number, from 1.
  std::vector<std::string> material_lines;
  std::vector<std::size_t> material_line_numbers;
};

/// Reads `text` (the whole file at `path`, named in interrupt errors) on
/// up to `threads` threads; nullopt where the fast path does not apply.
std::optional<ObjText> read_obj_text(std::string_view text, const std::string& path, unsigned threads);

}  // namespace atracer
