#include "atracer/scene/procedural.h"

#include "atracer/scene/instancing.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <numbers>
#include <set>
#include <functional>

#include "atracer/core/affine.h"
#include "atracer/scene/instancing.h"
#include "atracer/scene/procedural_util.h"
#include "atracer/scene/tessellate.h"
#include "atracer/util/error.h"
#include "atracer/util/memory.h"
#include "atracer/util/rng.h"
#include "atracer/util/parse.h"

namespace atracer {
namespace {

using procedural::FunctionFrames;
using procedural::kTwoPi;
using procedural::random_unit;

struct MeshBuilder {
  std::vector<Vec3> positions;
  std::vector<std::uint32_t> indices, material_ids;

  void quad(Vec3 a, Vec3 b, Vec3 c, Vec3 d, std::uint32_t mat) {
    const auto base = static_cast<std::uint32_t>(positions.size());
    positions.insert(positions.end(), {a, b, c, d});
    indices.insert(indices.end(), {base, base + 1, base + 2, base, base + 2, base + 3});
    material_ids.insert(material_ids.end(), {mat, mat});
  }
  /// UV sphere of unit radius at the origin: rings x (2 rings) segments.
  void sphere(unsigned rings, std::uint32_t mat) {
    const auto base = static_cast<std::uint32_t>(positions.size());
    const unsigned segs = 2 * rings;
    for (unsigned r = 0; r <= rings; ++r)
      for (unsigned s = 0; s < segs; ++s) positions.push_back(uv_sphere_point(r, rings, s, segs));
    for (unsigned r = 0; r < rings; ++r)
      for (unsigned s = 0; s < segs; ++s) {
        const std::uint32_t a = base + r * segs + s, b = base + r * segs + (s + 1) % segs;
        const std::uint32_t c = a + segs, d = b + segs;
        if (r != 0) { indices.insert(indices.end(), {a, c, b}); material_ids.push_back(mat); }
        if (r + 1 != rings) { indices.insert(indices.end(), {b, c, d}); material_ids.push_back(mat); }
      }
  }
};

Material colored(const std::string& name, Vec3 c) {
  Material m;
  m.name = name;
  m.diffuse = c;
  return m;
}

}  // namespace

Scene make_marbles(const MarblesParams& p) {
  if (p.marbles == 0 || p.frames == 0 || p.sphere_rings < 2) throw Error("marbles: parameters must be positive");
  const std::uint64_t rings = p.sphere_rings, per_marble_tris = 4 * rings * rings,
                      per_marble_verts = (rings + 1) * (2 * rings + 1);
  // The mesh, plus what the scene keeps besides it: every frame's marble
  // centres (frames x marbles x 12 bytes: 100,000 x 100,000 would be 120 GB;
  // the instances' transforms are computed from them), a material per
  // marble, and the mesh builder's working copies (positions and normals
  // while building).
  const std::uint64_t n_marbles = p.marbles, n_frames = p.frames;
  const std::uint64_t bytes = scene_memory_estimate(n_marbles * per_marble_verts, n_marbles * per_marble_tris, 1) +
                              n_frames * n_marbles * sizeof(Vec3) + n_marbles * (sizeof(Material) + 64) +
                              n_marbles * per_marble_verts * 2 * sizeof(Vec3);
  require_memory(bytes,
                 std::to_string(p.marbles) + " marbles of " + std::to_string(per_marble_tris) + " triangles over " +
                     std::to_string(p.frames) + " frames",
                 "marbles");
  Scene scene;
  scene.name = "marbles";
  scene.materials = {colored("floor", {0.75f, 0.75f, 0.7f}), colored("box", {0.55f, 0.45f, 0.35f})};
  MeshBuilder mb;
  const float W = 2.0f, H = 0.8f, F = 6.0f;  // box half-width, wall height, floor half-size
  mb.quad({-F, 0, -F}, {-F, 0, F}, {F, 0, F}, {F, 0, -F}, 0);
  mb.quad({-W, 0, -W}, {W, 0, -W}, {W, H, -W}, {-W, H, -W}, 1);
  mb.quad({-W, 0, W}, {-W, H, W}, {W, H, W}, {W, 0, W}, 1);
  mb.quad({-W, 0, -W}, {-W, H, -W}, {-W, H, W}, {-W, 0, W}, 1);
  mb.quad({W, 0, -W}, {W, 0, W}, {W, H, W}, {W, H, -W}, 1);
  const std::size_t static_vertices = mb.positions.size();

  Rng rng(p.seed);
  const float radius = 0.18f;
  struct Marble { Vec3 pos, vel, axis; float spin; };
  std::vector<Marble> marbles(p.marbles);
  const std::size_t sphere_first_vertex = mb.positions.size();
  for (unsigned i = 0; i < p.marbles; ++i) {
    const Vec3 c{rng.uniform(0.15f, 0.95f), rng.uniform(0.15f, 0.95f), rng.uniform(0.15f, 0.95f)};
    scene.materials.push_back(colored("marble" + std::to_string(i), c));
    mb.sphere(p.sphere_rings, static_cast<std::uint32_t>(scene.materials.size() - 1));
    marbles[i] = {{rng.uniform(-W + radius, W - radius), rng.uniform(1.5f, 6.0f), rng.uniform(-W + radius, W - radius)},
                  {rng.uniform(-1, 1), rng.uniform(-0.5f, 0.5f), rng.uniform(-1, 1)},
                  random_unit(rng), rng.uniform(2, 8)};
  }
  const std::size_t sphere_vertices = (mb.positions.size() - sphere_first_vertex) / p.marbles;
  const std::vector<Vec3> unit_sphere(mb.positions.begin() + static_cast<std::ptrdiff_t>(sphere_first_vertex),
                                      mb.positions.begin() + static_cast<std::ptrdiff_t>(sphere_first_vertex + sphere_vertices));

  // Simulate centres for every frame up front (a few KB); frames then evaluate in O(vertices).
  const float dt = 1.0f / 30.0f, g = -9.81f, restitution = 0.7f;
  auto centres_ptr = std::make_shared<std::vector<Vec3>>(static_cast<std::size_t>(p.frames) * p.marbles);
  std::vector<Vec3>& centres = *centres_ptr;
  for (unsigned f = 0; f < p.frames; ++f) {
    for (unsigned i = 0; i < p.marbles; ++i) centres[static_cast<std::size_t>(f) * p.marbles + i] = marbles[i].pos;
    for (auto& m : marbles) {
      for (int sub = 0; sub < 4; ++sub) {
        const float h = dt / 4;
        m.vel.y += g * h;
        m.pos += m.vel * h;
        if (m.pos.y < radius) { m.pos.y = radius; m.vel.y = -m.vel.y * restitution; m.vel.x *= 0.9f; m.vel.z *= 0.9f; }
        for (int a : {0, 2}) {
          if (m.pos.y < H + radius) {  // inside the walls' height: keep within the box
            if (m.pos[a] > W - radius) { m.pos[a] = W - radius; m.vel[a] = -std::fabs(m.vel[a]) * restitution; }
            if (m.pos[a] < -W + radius) { m.pos[a] = -W + radius; m.vel[a] = std::fabs(m.vel[a]) * restitution; }
          }
        }
      }
    }
  }
  const std::vector<Vec3> static_part(mb.positions.begin(), mb.positions.begin() + static_cast<std::ptrdiff_t>(static_vertices));
  const unsigned n = p.marbles;
  std::vector<Marble> spin(marbles);
  scene.vertex_count = mb.positions.size();
  const std::size_t total = scene.vertex_count;
  // Both lambdas share the centres (one copy, as the memory check counts).
  std::shared_ptr<const std::vector<Vec3>> shared_centres = std::move(centres_ptr);
  scene.frames = std::make_shared<FunctionFrames>(
      p.frames, [=, cs = shared_centres](std::size_t frame, std::vector<Vec3>& out) {
        out.resize(total);
        std::copy(static_part.begin(), static_part.end(), out.begin());
        const float t = static_cast<float>(frame) * dt;
        for (unsigned i = 0; i < n; ++i) {
          // One rotation a marble (a sine and cosine per vertex were most of a frame's time).
          const Vec3 c = (*cs)[frame * n + i];
          const Affine r = Affine::rotate(spin[i].axis, spin[i].spin * t);
          for (std::size_t v = 0; v < unit_sphere.size(); ++v) out[static_vertices + i * sphere_vertices + v] = c + r.vector(unit_sphere[v]) * radius;
        }
      },
      // The marbles shade smooth: each vertex's normal is its unit-sphere
      // position turned with the marble (the floor and box stay flat).
      static_cast<std::size_t>(n) * sphere_vertices, [=](std::size_t frame, std::vector<Vec3>& out) {
        out.resize(static_cast<std::size_t>(n) * sphere_vertices);
        const float t = static_cast<float>(frame) * dt;
        for (unsigned i = 0; i < n; ++i) {
          const Affine r = Affine::rotate(spin[i].axis, spin[i].spin * t);
          for (std::size_t v = 0; v < unit_sphere.size(); ++v) out[i * sphere_vertices + v] = r.vector(unit_sphere[v]);  // unit: a rotation
        }
      });
  scene.normal_indices.resize(mb.indices.size());
  for (std::size_t k = 0; k < mb.indices.size(); ++k)
    scene.normal_indices[k] = mb.indices[k] < static_vertices ? kInvalidId : static_cast<std::uint32_t>(mb.indices[k] - static_vertices);
  scene.indices = std::move(mb.indices);
  scene.material_ids = std::move(mb.material_ids);
  scene.camera = {{0.0f, 4.2f, 7.5f}, {0.0f, 0.6f, 0.0f}, {0, 1, 0}, 45.0f};
  scene.light.position = {3.0f, 9.0f, 4.0f};
  scene.has_camera = scene.has_light = true;
  scene.validate();

  // The objects: the floor and box (static), and one unit sphere placed by
  // each marble's transform of every frame (the soup's vertices are the same
  // motion: centre + Affine::rotate(axis, spin t) v radius).
  auto inst = std::make_shared<Instancing>();
  const std::size_t static_tris = 10, sphere_tris = (scene.triangle_count() - static_tris) / n;
  auto mesh = [&](std::vector<Vec3> pos, std::size_t first_tri, std::size_t tris, std::uint32_t base) {
    Scene m;
    m.name = scene.name + (first_tri == 0 ? " floor and box" : " marble");
    m.vertex_count = pos.size();
    m.indices.assign(scene.indices.begin() + static_cast<std::ptrdiff_t>(3 * first_tri),
                     scene.indices.begin() + static_cast<std::ptrdiff_t>(3 * (first_tri + tris)));
    for (std::uint32_t& i : m.indices) i -= base;
    m.material_ids.assign(tris, 0);
    m.materials = {Material{}};
    m.frames = StoredFrames::one(std::move(pos));
    m.validate();
    return m;
  };
  inst->meshes.push_back(mesh(static_part, 0, static_tris, 0));
  inst->meshes.push_back(mesh(unit_sphere, static_tris, sphere_tris, static_cast<std::uint32_t>(sphere_first_vertex)));
  inst->instances.assign(1 + n, SceneInstance{1});
  inst->instances[0].mesh = 0;
  inst->motion = std::make_shared<FunctionMotion>(p.frames, [=, cs = shared_centres](std::size_t frame, std::vector<Affine>& out) {
    out.assign(1 + n, Affine{});
    const float t = static_cast<float>(frame) * dt;
    for (unsigned i = 0; i < n; ++i)
      out[1 + i] = Affine::translate((*cs)[frame * n + i]) * Affine::rotate(spin[i].axis, spin[i].spin * t) *
                   Affine::scale({radius, radius, radius});
  });
  inst->finish(scene);
  scene.instancing = std::move(inst);
  return scene;
}

Scene make_sphere(Vec3 centre, float radius, unsigned rings, const Material& material) {
  if (rings < 2 || !(radius > 0)) throw Error("sphere: needs at least 2 rings and a positive radius");
  MeshBuilder mb;
  mb.sphere(rings, 0);
  Scene scene;
  scene.name = "sphere";
  for (Vec3& p : mb.positions) p = centre + p * radius;
  scene.vertex_count = mb.positions.size();
  scene.indices = std::move(mb.indices);
  scene.material_ids = std::move(mb.material_ids);
  scene.materials = {material};
  scene.frames = StoredFrames::one(std::move(mb.positions));
  scene.validate();
  return scene;
}

namespace {
/// The closed cube's turn: 0.5 rad about the unit axis (1, 2, 3) / sqrt(14), so no face is axis-aligned.
Affine cube_turn() { return Affine::rotate(normalize(Vec3{1, 2, 3}), 0.5f); }
}  // namespace

Scene make_closed_mesh(const std::string& kind, unsigned level) {
  if (level == 0 || level > 2048) throw Error("closed mesh: the level must be in [1, 2048], got " + std::to_string(level));
  std::vector<Vec3> pos;
  std::vector<std::uint32_t> idx;
  auto quad = [&](std::uint32_t a, std::uint32_t b, std::uint32_t c, std::uint32_t d) {
    idx.insert(idx.end(), {a, b, c, a, c, d});
  };
  if (kind == "icosphere") {
    if (level > 8) throw Error("closed mesh: an icosphere level must be at most 8, got " + std::to_string(level));
    const float g = (1.0f + std::sqrt(5.0f)) / 2.0f;
    pos = {{-1, g, 0}, {1, g, 0}, {-1, -g, 0}, {1, -g, 0}, {0, -1, g}, {0, 1, g},
           {0, -1, -g}, {0, 1, -g}, {g, 0, -1}, {g, 0, 1}, {-g, 0, -1}, {-g, 0, 1}};
    idx = {0, 11, 5, 0, 5, 1, 0, 1, 7, 0, 7, 10, 0, 10, 11, 1, 5, 9, 5, 11, 4, 11, 10, 2, 10, 7, 6, 7, 1, 8,
           3, 9, 4, 3, 4, 2, 3, 2, 6, 3, 6, 8, 3, 8, 9, 4, 9, 5, 2, 4, 11, 6, 2, 10, 8, 6, 7, 9, 8, 1};
    for (Vec3& p : pos) p = normalize(p);
    for (unsigned l = 0; l < level; ++l) {
      std::map<std::pair<std::uint32_t, std::uint32_t>, std::uint32_t> mid;
      auto midpoint = [&](std::uint32_t a, std::uint32_t b) {
        const auto key = std::minmax(a, b);
        const auto it = mid.find(key);
        if (it != mid.end()) return it->second;
        pos.push_back(normalize(pos[a] + pos[b]));
        return mid[key] = static_cast<std::uint32_t>(pos.size() - 1);
      };
      std::vector<std::uint32_t> next;
      for (std::size_t t = 0; t < idx.size(); t += 3) {
        const std::uint32_t a = idx[t], b = idx[t + 1], c = idx[t + 2];
        const std::uint32_t ab = midpoint(a, b), bc = midpoint(b, c), ca = midpoint(c, a);
        next.insert(next.end(), {a, ab, ca, b, bc, ab, c, ca, bc, ab, bc, ca});
      }
      idx = std::move(next);
    }
  } else if (kind == "torus") {
    const unsigned nu = 4 * level, nv = 2 * level;
    const float two_pi = kTwoPi;
    for (unsigned i = 0; i < nu; ++i)
      for (unsigned j = 0; j < nv; ++j) {
        const float u = two_pi * static_cast<float>(i) / static_cast<float>(nu), v = two_pi * static_cast<float>(j) / static_cast<float>(nv);
        const float ring = 1.0f + 0.35f * std::cos(v);
        pos.push_back({ring * std::cos(u), ring * std::sin(u), 0.35f * std::sin(v)});
      }
    auto at = [&](unsigned i, unsigned j) { return static_cast<std::uint32_t>((i % nu) * nv + (j % nv)); };
    for (unsigned i = 0; i < nu; ++i)
      for (unsigned j = 0; j < nv; ++j) quad(at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1));
  } else if (kind == "cube") {
    const unsigned n = level;
    std::map<std::array<unsigned, 3>, std::uint32_t> lattice;
    const Affine turn = cube_turn();
    auto vertex = [&](std::array<unsigned, 3> c) {
      const auto it = lattice.find(c);
      if (it != lattice.end()) return it->second;
      Vec3 p;
      for (int a = 0; a < 3; ++a) p[a] = -1.0f + 2.0f * static_cast<float>(c[static_cast<std::size_t>(a)]) / static_cast<float>(n);
      pos.push_back(turn.point(p));
      return lattice[c] = static_cast<std::uint32_t>(pos.size() - 1);
    };
    for (unsigned axis = 0; axis < 3; ++axis)
      for (unsigned side = 0; side <= n; side += n) {
        const unsigned ua = (axis + 1) % 3, va = (axis + 2) % 3;
        for (unsigned i = 0; i < n; ++i)
          for (unsigned j = 0; j < n; ++j) {
            auto corner = [&](unsigned di, unsigned dj) {
              std::array<unsigned, 3> c{};
              c[axis] = side; c[ua] = i + di; c[va] = j + dj;
              return vertex(c);
            };
            quad(corner(0, 0), corner(1, 0), corner(1, 1), corner(0, 1));
          }
      }
  } else {
    throw Error("closed mesh: unknown kind " + quote_token(kind) + " (icosphere, torus, cube)");
  }
  Scene scene;
  scene.name = kind + "-" + std::to_string(level);
  scene.vertex_count = pos.size();
  scene.indices = std::move(idx);
  scene.material_ids.assign(scene.indices.size() / 3, 0);
  scene.materials = {colored("default", {0.8f, 0.6f, 0.4f})};
  scene.frames = StoredFrames::one(std::move(pos));
  scene.validate();
  return scene;
}

std::vector<Ray> closed_mesh_probe_rays(const std::string& kind, const Scene& mesh, unsigned per_target, std::uint64_t seed) {
  if (kind != "icosphere" && kind != "torus" && kind != "cube")
    throw Error("closed mesh rays: unknown kind " + quote_token(kind) + " (icosphere, torus, cube)");
  const FrameData frame(mesh, 0);
  const SceneView view = frame.view();
  std::vector<Vec3> targets(view.positions.begin(), view.positions.end());
  Rng rng(seed);
  std::set<std::pair<std::uint32_t, std::uint32_t>> edges;
  for (std::size_t t = 0; t < mesh.indices.size(); t += 3)
    for (int k = 0; k < 3; ++k) edges.insert(std::minmax(mesh.indices[t + static_cast<std::size_t>(k)], mesh.indices[t + static_cast<std::size_t>((k + 1) % 3)]));
  const Affine turn = cube_turn();
  auto in_ball = [&](float r) {
    for (;;) {
      const Vec3 p{rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)};
      if (dot(p, p) <= 1.0f) return p * r;
    }
  };
  auto on_sphere = [&](float r) {
    for (;;) {
      const Vec3 p = in_ball(1.0f);
      const float l = length(p);
      if (l > 0.1f) return p * (r / l);
    }
  };
  // Distance from the solid's centre (the origin) to the line o + s d.
  auto line_distance = [](Vec3 o, Vec3 d) { return length(cross(o, d)) / length(d); };
  std::vector<Ray> rays;
  rays.reserve((targets.size() + edges.size()) * per_target);
  auto aim = [&](Vec3 target) {
    for (unsigned k = 0; k < per_target; ++k) {
      Vec3 o;
      const bool outside = kind != "torus" && (k & 1u);
      if (kind == "icosphere") {
        o = in_ball(0.6f);
        if (outside) do { o = on_sphere(4.0f); } while (!(line_distance(o, target - o) < 0.8f));
      } else if (kind == "cube") {
        o = turn.point({rng.uniform(-0.9f, 0.9f), rng.uniform(-0.9f, 0.9f), rng.uniform(-0.9f, 0.9f)});
        if (outside) do { o = on_sphere(5.0f); } while (!(line_distance(o, target - o) < 0.9f));
      } else {  // torus: near the tube's centre line in the target's own cross-section
        const float u = std::atan2(target.y, target.x);
        o = Vec3{std::cos(u), std::sin(u), 0.0f} + in_ball(0.15f);
      }
      rays.push_back({o, 0.0f, target - o, kInfinity});
    }
  };
  for (const Vec3& t : targets) aim(t);
  for (const auto& [a, b] : edges) {
    const float s = rng.uniform(0.02f, 0.98f);
    aim(view.positions[a] + (view.positions[b] - view.positions[a]) * s);
  }
  return rays;
}

Scene make_random_triangles(std::size_t count, std::uint64_t seed) {
  if (count == 0) throw Error("random triangles: count must be positive");
  require_memory(scene_memory_estimate(3 * count, count, 1), std::to_string(count) + " random triangles",
                 "random triangles");
  Scene scene;
  scene.name = "random-" + std::to_string(count);
  Rng rng(seed);
  const float size = 1.5f / std::cbrt(static_cast<float>(count));
  std::vector<Vec3> pos;
  pos.reserve(3 * count);
  for (std::size_t i = 0; i < count; ++i) {
    const Vec3 c{rng.uniform(), rng.uniform(), rng.uniform()};
    for (int k = 0; k < 3; ++k)
      pos.push_back(c + Vec3{rng.uniform(-size, size), rng.uniform(-size, size), rng.uniform(-size, size)});
  }
  scene.vertex_count = pos.size();
  scene.indices.resize(3 * count);
  for (std::size_t i = 0; i < scene.indices.size(); ++i) scene.indices[i] = static_cast<std::uint32_t>(i);
  scene.material_ids.assign(count, 0);
  scene.materials = {colored("default", {0.8f, 0.6f, 0.4f})};
  std::vector<std::vector<Vec3>> frames;
  frames.push_back(std::move(pos));
  scene.frames = std::make_shared<StoredFrames>(std::move(frames));
  scene.validate();
  return scene;
}

}  // namespace atracer
