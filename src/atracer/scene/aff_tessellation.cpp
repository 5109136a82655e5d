// The AFF spheres and cones as triangles (aff_tessellation.h): their
// arguments checked, the grids of vertices, normals and triangles, and the
// checks before a grid joins the scene.
#include "atracer/scene/aff_tessellation.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>
#include <string>

#include "atracer/scene/aff_lexer.h"
#include "atracer/scene/scene.h"
#include "atracer/scene/tessellate.h"
#include "atracer/util/memory.h"

namespace atracer::aff {

Tessellated read_sphere(Lexer& lex, unsigned segs) {
  const Vec3 c = lex.vec3("a sphere centre");
  const float r = lex.number("a sphere radius");
  if (r == 0.0f) lex.fail("a sphere radius must not be 0");
  const float radius = std::fabs(r), side = r < 0 ? -1.0f : 1.0f;
  const unsigned rings = std::max(2u, segs / 2);
  Tessellated out;
  std::vector<Vec3>& v = out.vertices;
  std::vector<Vec3>& n = out.normals;
  std::vector<std::uint32_t>& tris = out.triangles;
  auto add = [&](Vec3 dir) { v.push_back(c + dir * radius); n.push_back(dir * side); };
  add({0, 1, 0});
  for (unsigned i = 1; i < rings; ++i)
    for (unsigned j = 0; j < segs; ++j) {
      // z negated: AFF's segments go round the y axis the other way from the procedural spheres'.
      const Vec3 d = uv_sphere_point(i, rings, j, segs);
      add({d.x, d.y, -d.z});
    }
  add({0, -1, 0});
  const std::uint32_t south = static_cast<std::uint32_t>(v.size() - 1);
  auto ring = [&](unsigned i, unsigned j) { return 1 + (i - 1) * segs + j % segs; };
  for (unsigned j = 0; j < segs; ++j) {
    tris.insert(tris.end(), {0, ring(1, j), ring(1, j + 1)});
    for (unsigned i = 1; i + 1 < rings; ++i)
      tris.insert(tris.end(), {ring(i, j), ring(i + 1, j), ring(i + 1, j + 1), ring(i, j), ring(i + 1, j + 1), ring(i, j + 1)});
    tris.insert(tris.end(), {ring(rings - 1, j), south, ring(rings - 1, j + 1)});
  }
  return out;
}

Tessellated read_cone(Lexer& lex, unsigned segs) {
  const Vec3 b = lex.vec3("a cone base point");
  float rb = lex.number("a cone base radius");
  const Vec3 a = lex.vec3("a cone apex point");
  float ra = lex.number("a cone apex radius");
  float side = 1.0f;
  if (rb < 0 || ra < 0) {
    if (!(rb <= 0 && ra <= 0)) lex.fail("cone radii must have the same sign (both negative: inside visible), got " +
                                        std::to_string(rb) + " and " + std::to_string(ra));
    rb = -rb; ra = -ra; side = -1.0f;
  }
  if (rb == 0 && ra == 0) lex.fail("a cone needs a radius that is not 0");
  const Vec3 axis = a - b;
  if (!is_finite(axis)) lex.fail("the cone's axis from base to apex is longer than single precision holds");
  const auto ax = static_cast<double>(axis.x), ay = static_cast<double>(axis.y), az = static_cast<double>(axis.z);
  const double hd = std::sqrt(ax * ax + ay * ay + az * az);  // in double: the square of 1e20 overflows float
  if (!(hd > 0)) lex.fail("the cone's base and apex coincide");
  // Closer than float's smallest normal number, the axis has no direction
  // (subnormals may read as 0, and 1 / h overflows).
  if (!(hd >= static_cast<double>(std::numeric_limits<float>::min())))
  {
    char apart[32];
    std::snprintf(apart, sizeof apart, "%.3g", hd);
    lex.fail(std::string("the cone's base and apex nearly coincide (") + apart + " apart): the cone has no axis");
  }
  const float h = static_cast<float>(hd);
  const Vec3 w{static_cast<float>(ax / hd), static_cast<float>(ay / hd), static_cast<float>(az / hd)};
  const Vec3 u = normalize(cross(w, std::fabs(w.x) < 0.9f ? Vec3{1, 0, 0} : Vec3{0, 1, 0})), vv = cross(w, u);
  constexpr float kPi = std::numbers::pi_v<float>;
  Tessellated out;
  std::vector<Vec3>& v = out.vertices;
  std::vector<Vec3>& n = out.normals;
  for (unsigned j = 0; j < segs; ++j) {
    const float phi = 2 * kPi * static_cast<float>(j) / static_cast<float>(segs);
    const Vec3 radial = u * std::cos(phi) + vv * std::sin(phi);
    // radial h + w (rb - ra), scaled by 1 / max(h, |rb - ra|) before normalising (no overflow).
    const float scale = 1.0f / std::max(h, std::fabs(rb - ra));
    const Vec3 normal = normalize(radial * (h * scale) + w * ((rb - ra) * scale)) * side;
    v.push_back(b + radial * rb); n.push_back(normal);
    v.push_back(a + radial * ra); n.push_back(normal);
  }
  std::vector<std::uint32_t>& tris = out.triangles;
  for (unsigned j = 0; j < segs; ++j) {
    const std::uint32_t b0 = 2 * j, a0 = 2 * j + 1, b1 = 2 * ((j + 1) % segs), a1 = b1 + 1;
    if (rb > 0) tris.insert(tris.end(), {b0, b1, a0});
    if (ra > 0) tris.insert(tris.end(), {b1, a1, a0});
  }
  return out;
}

void check_tessellated(Lexer& lex, const Tessellated& t, std::size_t vertices, std::size_t triangles) {
  // Tessellation multiplies what a line of text makes: check the memory it will take as it grows.
  const std::size_t total = triangles + t.triangles.size() / 3;
  if (total / (1u << 20) != triangles / (1u << 20) || total >= 0x3fffffffu) {
    if (total >= 0x3fffffffu) lex.fail("the tessellated spheres and cones make more than 2^30 triangles");
    require_memory(scene_memory_estimate(vertices + t.vertices.size(), total, 1),
                   "the tessellated scene (" + std::to_string(total) + " triangles so far)", lex.path() + ":" + std::to_string(lex.line()));
  }
  for (const Vec3& p : t.vertices) {  // named here, with the line, rather than when the frame is checked
    if (!is_finite(p)) lex.fail("the tessellated surface is not finite (its size overflows single precision)");
    if (std::fabs(p.x) > kMaxVertexCoordinate || std::fabs(p.y) > kMaxVertexCoordinate || std::fabs(p.z) > kMaxVertexCoordinate)
      lex.fail("the tessellated surface reaches beyond +-1e10, where the single-precision triangle test overflows");
  }
}

}  // namespace atracer::aff
