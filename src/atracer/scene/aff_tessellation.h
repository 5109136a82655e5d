#pragma once
/// \file The AFF (NFF) spheres `s` and cones `c` (aff_loader.cpp), read and
/// tessellated at load into triangles with the exact normals, with
/// AffOptions::tessellation segments around. Internal to the AFF loader
/// (aff_*.cpp).
#include <cstddef>
#include <cstdint>
#include <vector>

#include "atracer/core/vec.h"

namespace atracer::aff {

class Lexer;

/// A tessellated surface: vertices with their normals (one each), and
/// triangles (a, b, c) into them (relative indices).
struct Tessellated {
  std::vector<Vec3> vertices, normals;
  std::vector<std::uint32_t> triangles;
};

/// `s cx cy cz r` after the `s`: a UV sphere of N segments around and N/2
/// rings (N = `segs`), one vertex at each pole, 2 N (N/2 - 1) triangles with
/// the exact normals. r < 0 (only the inside visible): the normals point
/// inwards.
Tessellated read_sphere(Lexer& lex, unsigned segs);

/// `c bx by bz br ax ay az ar` after the `c`: a cone or cylinder from the
/// base to the apex, without caps, as N quads around (N = `segs`) split in
/// two triangles each, or N triangles where one radius is 0; normals are the
/// exact ones of the cone's side. Both radii negative: only the inside is
/// visible (NFF); the radii are used as positive and the normals point inwards.
Tessellated read_cone(Lexer& lex, unsigned segs);

/// Before `t` joins a scene of `vertices` vertices and `triangles`
/// triangles: the memory the scene will take (checked each 2^20 triangles;
/// 2^30 at most), and every vertex finite and within +-kMaxVertexCoordinate.
/// Errors name the lexer's line.
void check_tessellated(Lexer& lex, const Tessellated& t, std::size_t vertices, std::size_t triangles);

}  // namespace atracer::aff
