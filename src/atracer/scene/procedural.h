#pragma once
/// \file Deterministic procedural scenes: they need no data, so the program
/// runs anywhere and tests can scale the triangle count.
#include <cstdint>
#include <string>

#include "atracer/scene/scene.h"

namespace atracer {

struct MarblesParams {
  unsigned marbles = 48;       ///< Number of falling spheres.
  unsigned frames = 60;        ///< Animation length.
  unsigned sphere_rings = 8;   ///< Sphere tessellation: rings x 2 rings segments.
  std::uint64_t seed = 1;
};

/// Marbles falling under gravity into an open box standing on a floor, bouncing
/// off the floor and walls (the thesis's "marbles", rebuilt). Rigid motion:
/// each marble translates and spins; topology is fixed.
Scene make_marbles(const MarblesParams& params);

/// A closed UV sphere (rings x 2 rings segments) with one material.
Scene make_sphere(Vec3 centre, float radius, unsigned rings, const Material& material);

/// Closed meshes whose triangles share their vertices (by index, hence bit for
/// bit), for the watertight tests: "icosphere" (an icosahedron subdivided
/// `level` times, 20 4^level triangles, vertices on the unit sphere), "torus"
/// (radii 1 and 0.35, 4 level x 2 level quads split in two) and "cube" (the
/// cube [-1, 1]^3 with level x level quads per face, turned about a skew axis
/// so no face is axis-aligned). Throws Error for another kind or level 0.
Scene make_closed_mesh(const std::string& kind, unsigned level);

/// Rays that probe a closed mesh from make_closed_mesh(kind, ...) for leaks:
/// each is aimed at a vertex or at a random point of an edge (every vertex and
/// every edge is a target `per_target` times), with dir = target - origin, so
/// the surface lies at t = 1. Origins are random points inside the solid (all
/// directions) and, for the convex icosphere and cube, points outside whose
/// line passes well inside (no grazing rays): every ray must hit at t <= 1.
std::vector<Ray> closed_mesh_probe_rays(const std::string& kind, const Scene& mesh, unsigned per_target, std::uint64_t seed);

/// `count` random triangles in the unit cube, each about count^(-1/3) across;
/// a static scene for scaling tests.
Scene make_random_triangles(std::size_t count, std::uint64_t seed);

/// Makes `base` (frame 0) explode: every triangle gets its own vertices and
/// flies off on its own path, spinning about its centroid (the thesis's
/// "exploding dragon"). Frame 0 is the intact mesh; motion grows with t^3.
Scene make_explode(const Scene& base, unsigned frames, std::uint64_t seed);

/// Rigid parts: `parts` regions of `base` (the triangles nearest to random
/// centres, within a radius) move and turn as rigid bodies on smooth paths
/// while the rest stays still (like the thesis's toasters and fairy forest).
/// Triangles get their own vertices so parts separate cleanly.
Scene make_rigid(const Scene& base, unsigned frames, std::uint64_t seed, unsigned parts = 4);

/// A smooth deformation of `base` (a twist about the vertical axis growing with
/// height, plus a travelling wave), like the thesis's hand and ben. Shared
/// vertices stay shared.
Scene make_deform(const Scene& base, unsigned frames, std::uint64_t seed);

/// Each of the three drops `base`'s own vertex normals, which belong to its
/// frames: the animation shades smooth with normals recomputed from each new
/// frame.
/// Applies animation `kind` ("explode", "rigid" or "deform"); throws Error for another kind.
Scene make_animation(const Scene& base, const std::string& kind, unsigned frames, std::uint64_t seed);

}  // namespace atracer
