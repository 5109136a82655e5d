#pragma once
/// \file The OBJ loader's pieces (internal): one file as the loader uses
/// it, and tinyobjloader's path (the loader's checks, then tinyobjloader)
/// and its reading of the materials, which the fast path (obj_text.h)
/// leaves to it.
#include <cstdint>
#include <string>
#include <vector>

#include "tiny_obj_loader.h"

namespace atracer {

/// Fixed-fan triangulation of every face, in file order.
struct Topology {
  std::vector<std::uint32_t> indices, texcoord_indices, normal_indices, material_ids;
  bool has_texcoords = true;
  bool has_normals = false;  ///< Some corner has a `vn` (the others shade flat: kInvalidId).
};

/// One file as the loader uses it, from either path: tinyobjloader's
/// numbers (3, 3 and 2 a vertex, normal and texture coordinate), the faces
/// fanned, the materials and tinyobjloader's warnings.
struct ObjFile {
  std::vector<float> vertices, normals, texcoords;
  Topology topology;
  std::vector<tinyobj::material_t> materials;
  std::string warnings;
};

/// tinyobjloader's path: the loader's checks (every error names the file
/// and line), then tinyobjloader's parse of the text (which the checks may
/// rewrite: `fo` to `f`, faces of more than 255 corners fanned), fanned.
ObjFile read_obj_tinyobj(const std::string& path, std::string& text);

/// tinyobjloader's reading of the materials of a file the fast path read,
/// from its `mtllib` and `usemtl` lines in order (ObjText::material_lines,
/// with the lines it warns of, and their line numbers): the materials and
/// the warnings (the whole file's, with its line numbers) into `out`, and
/// each usemtl line's material (-1: none) into `usemtl_ids`.
void read_obj_materials(const std::string& path, const std::vector<std::string>& material_lines,
                        const std::vector<std::size_t>& line_numbers, ObjFile& out, std::vector<int>& usemtl_ids);

}  // namespace atracer
