#include "atracer/scene/forest.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <memory>

#include "atracer/core/affine.h"
#include "atracer/scene/catalog.h"
#include "atracer/scene/instanced_frame.h"
#include "atracer/scene/instancing.h"
#include "atracer/scene/procedural_util.h"
#include "atracer/util/error.h"
#include "atracer/util/memory.h"
#include "atracer/util/parse.h"
#include "atracer/util/rng.h"

namespace atracer {
namespace {

/// Frame 0 of `in` as a mesh of one stored frame (its soup; normals of frame 0).
Scene still_mesh(const Scene& in_scene) {
  Scene in = select_frames(in_scene, FrameRange{0, 0});
  if (in.instancing) flatten_instances(in);
  const FrameData f(in, 0);
  Scene m;
  m.name = in.name;
  m.vertex_count = in.vertex_count;
  m.indices = in.indices;
  m.material_ids = in.material_ids;
  m.texcoords = in.texcoords;
  m.texcoord_indices = in.texcoord_indices;
  m.normal_indices = in.normal_indices;
  m.smooth = in.smooth;
  m.materials = in.materials;
  std::vector<Vec3> positions, normals;
  if (!in.normal_indices.empty()) in.frames->normals(0, normals);
  in.frames->positions(0, positions);
  m.frames = StoredFrames::one(std::move(positions), std::move(normals));
  m.warnings = in.warnings;
  m.validate();
  return m;
}

/// Where one copy stands and how it moves.
struct Tree {
  float x, z, yaw, scale, phase;
  bool moves;
};

}  // namespace

Scene make_forest(const Scene& mesh_in, const ForestParams& p) {
  if (p.instances == 0 || p.instances > 1000000) throw Error("forest: instances must be in [1, 1000000], got " + std::to_string(p.instances));
  if (p.frames == 0) throw Error("forest: frames must be positive");
  Scene mesh = still_mesh(mesh_in);
  if (mesh.triangle_count() == 0) throw Error("forest: the mesh " + quote_token(mesh.name) + " has no triangles");
  const std::uint64_t triangles = std::uint64_t{p.instances} * mesh.triangle_count() + 2;
  if (triangles > 0xFFFFFFFEu)
    throw Error("forest: " + std::to_string(p.instances) + " instances of the " + std::to_string(mesh.triangle_count()) + "-triangle mesh " +
                quote_token(mesh.name) + " are " + std::to_string(triangles) +
                " triangles; a hit numbers its triangle in 32 bits, so at most 4294967294 (use fewer instances or a smaller mesh)");
  // Per instance: its placement, its transform in two frames' arrays (the
  // view's and the structure's) and its top-level share (about 64 bytes).
  require_memory(std::uint64_t{p.instances} * (sizeof(Tree) + 2 * sizeof(Affine) + 64 + 2 * sizeof(BBox)),
                 "a forest of " + std::to_string(p.instances) + " instances", "forest");

  const BBox box = FrameData(mesh, 0).view().bounds();
  const Vec3 e = box.extent();
  float footprint = std::max(e.x, e.z);
  if (!(footprint > 0)) footprint = std::max({e.x, e.y, e.z, 1e-3f});
  const float height = e.y > 0 ? e.y : footprint;
  const float cell = 1.3f * footprint;
  const auto side = static_cast<unsigned>(std::ceil(std::sqrt(static_cast<double>(p.instances))));
  const float half = 0.5f * static_cast<float>(side) * cell;
  // Within the coordinate range, with the ground's margin and a scaled, turned mesh's reach.
  const float reach = half + cell + 2 * std::max({footprint, height, max_component(max(box.hi, -box.lo))});
  if (!(reach < kMaxVertexCoordinate)) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "forest: %u instances of a mesh %.3g across spread to +-%.3g, beyond +-1e10", p.instances,
                  static_cast<double>(footprint), static_cast<double>(reach));
    throw Error(std::string(buf) + ", where the single-precision triangle test overflows (use fewer instances or a smaller mesh)");
  }
  // The mesh stands on the plane y = 0 with its footprint centred on the origin.
  const Affine to_base = Affine::translate({-0.5f * (box.lo.x + box.hi.x), -box.lo.y, -0.5f * (box.lo.z + box.hi.z)});

  auto trees = std::make_shared<std::vector<Tree>>(p.instances);
  Rng rng(p.seed, 0x666f72657374ULL);  // "forest"
  for (unsigned k = 0; k < p.instances; ++k) {
    Tree& t = (*trees)[k];
    const unsigned row_index = k / side;
    const float col = static_cast<float>(k % side), row = static_cast<float>(row_index);
    t.x = (col + 0.5f + rng.uniform(-0.2f, 0.2f)) * cell - half;
    t.z = (row + 0.5f + rng.uniform(-0.2f, 0.2f)) * cell - half;
    t.yaw = rng.uniform(0.0f, procedural::kTwoPi);
    t.scale = rng.uniform(0.8f, 1.2f);
    t.phase = rng.uniform(0.0f, procedural::kTwoPi);
    t.moves = rng.uniform() < 0.1f;
  }

  Scene scene;
  scene.name = "forest";
  scene.warnings = mesh.warnings;
  scene.materials = mesh.materials;
  Material ground;
  ground.name = "forest ground";
  ground.diffuse = {0.36f, 0.42f, 0.26f};
  scene.materials.push_back(ground);
  const auto ground_id = static_cast<std::uint32_t>(scene.materials.size() - 1);
  scene.frames = std::make_shared<procedural::FunctionFrames>(p.frames, [](std::size_t, std::vector<Vec3>& out) { out.clear(); });
  const float w = half + cell;
  // From beyond the front edge, a little above the trees, across the forest.
  scene.camera = {{0.25f * half, 3 * height + 0.08f * half, half + 3 * cell}, {0.0f, height, 0.0f}, {0, 1, 0}, 45.0f};
  scene.light.position = {0.5f * half, 3 * half + 10 * height, 0.8f * half};
  scene.has_camera = scene.has_light = true;

  Scene plane;
  plane.name = "forest ground";
  plane.vertex_count = 4;
  plane.indices = {0, 2, 1, 0, 3, 2};
  plane.material_ids = {ground_id, ground_id};
  plane.materials = scene.materials;  // a soupless scene's mesh ids index the scene's
  plane.frames = std::make_shared<StoredFrames>(std::vector<std::vector<Vec3>>{{{-w, 0, -w}, {w, 0, -w}, {w, 0, w}, {-w, 0, w}}});
  plane.validate();

  auto inst = std::make_shared<Instancing>();
  inst->soupless = true;
  inst->meshes.push_back(std::move(plane));
  inst->meshes.push_back(std::move(mesh));
  inst->instances.assign(1 + std::size_t{p.instances}, SceneInstance{1});
  inst->instances[0].mesh = 0;
  const float frames = static_cast<float>(p.frames);
  inst->motion = std::make_shared<FunctionMotion>(p.frames, [=](std::size_t frame, std::vector<Affine>& out) {
    out.resize(trees->size() + 1);
    out[0] = Affine{};
    const float t = procedural::kTwoPi * static_cast<float>(frame) / frames;
    for (std::size_t k = 0; k < trees->size(); ++k) {
      const Tree& tr = (*trees)[k];
      const float s = tr.moves ? std::sin(t + tr.phase) : 0.0f;
      const float yaw = tr.yaw + 0.6f * s, hop = 0.15f * height * tr.scale * std::fabs(s);
      out[1 + k] = Affine::translate({tr.x, hop, tr.z}) * Affine::rotate({0, 1, 0}, yaw) * Affine::scale({tr.scale, tr.scale, tr.scale}) * to_base;
    }
  });
  inst->finish(scene);
  scene.instancing = std::move(inst);
  scene.validate();
  return scene;
}

}  // namespace atracer
