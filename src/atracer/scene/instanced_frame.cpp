#include "atracer/scene/instanced_frame.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>

#include "atracer/scene/procedural_util.h"
#include "atracer/util/error.h"
#include "atracer/util/memory.h"

namespace atracer {

void InstancedFrame::load(const Scene& scene, std::size_t frame) {
  ATRACER_CHECK(scene.instancing && scene.instancing->soupless, "an instanced frame needs a scene that stores no soup");
  const Instancing& inst = *scene.instancing;
  const bool same_scene = inst_ == scene.instancing && meshes_.size() == inst.meshes.size();
  inst_ = scene.instancing;
  inst.transforms(frame, to_world_);
  if (!same_scene) {
    static std::atomic<std::uint64_t> serials{0};
    serial_ = ++serials;
    owners_ = InstanceOwners(inst);
    any_texcoords_ = false;
    for (const Scene& m : inst.meshes) any_texcoords_ = any_texcoords_ || !m.texcoord_indices.empty();
    meshes_.clear();
    meshes_.reserve(inst.meshes.size());
    mesh_boxes_.clear();
    for (const Scene& m : inst.meshes) {
      meshes_.emplace_back(m, m.frame_count() > 1 ? frame : 0);
      mesh_boxes_.push_back(meshes_.back().view().bounds());
    }
  } else {
    for (std::size_t m = 0; m < meshes_.size(); ++m)
      if (inst.mesh_deforms(m)) {
        meshes_[m].load(inst.meshes[m], frame);
        mesh_boxes_[m] = meshes_[m].view().bounds();
      }
  }
  bounds_ = BBox{};
  for (std::size_t i = 0; i < to_world_.size(); ++i) {
    if (!to_world_[i].finite())
      throw Error(scene.name, 0, "frame " + std::to_string(frame) + ": instance " + std::to_string(i) + "'s transform is not finite");
    // Unpadded (for framing and ray offsets; the top level pads its own).
    const BBox b = to_world_[i].box(mesh_boxes_[inst.instances[i].mesh]);
    if (b.empty()) continue;
    if (max_component(max(b.hi, -b.lo)) > kMaxVertexCoordinate)
      throw Error(scene.name, 0, "frame " + std::to_string(frame) + ": instance " + std::to_string(i) +
                                     " lies beyond +-1e10, where the single-precision triangle test overflows");
    bounds_.extend(b);
  }
}

InstancedFrame::Located InstancedFrame::locate(std::uint32_t t) const {
  // Shading asks of one hit's triangle three or four times (its corners,
  // normal, material, coordinates): the last answer of each thread is kept.
  struct Last {
    std::uint64_t serial = 0;  ///< Of the instances it was found in (an address may be reused).
    std::uint32_t t = 0;
    Located where{};
  };
  thread_local Last last;
  if (last.serial == serial_ && last.t == t) return last.where;
  const std::uint32_t i = owners_.of(t);
  last = {serial_, t, {i, inst_->instances[i].mesh, t - owners_.first(i)}};
  return last.where;
}

Triangle InstancedFrame::triangle(std::uint32_t t) const {
  const Located l = locate(t);
  const Triangle o = meshes_[l.mesh].view().triangle(l.triangle);
  const Affine& w = to_world_[l.instance];
  return {w.point(o.p0), w.point(o.p1), w.point(o.p2)};
}

Vec3 InstancedFrame::shading_normal(const Hit& hit, Vec3 ng) const {
  const Located l = locate(hit.prim);
  const SceneView m = meshes_[l.mesh].view();
  if (m.normal_indices.empty()) return ng;
  const std::uint32_t* ni = &m.normal_indices[3 * static_cast<std::size_t>(l.triangle)];
  if (ni[0] == kInvalidId || ni[1] == kInvalidId || ni[2] == kInvalidId) return ng;
  const Affine& w = to_world_[l.instance];
  // Each vertex normal to the world and made unit first, as the flattened
  // soup stores them (flatten_instances), then interpolated as for a soup.
  auto world = [&](std::uint32_t k) { return unit_or_zero(w.normal(m.normals[k])); };
  return shading_normal_towards(at_hit(hit, world(ni[0]), world(ni[1]), world(ni[2])), ng);
}

std::uint32_t InstancedFrame::material(std::uint32_t t) const {
  const Located l = locate(t);
  return meshes_[l.mesh].view().material_ids[l.triangle];
}

bool InstancedFrame::texcoord(const Hit& hit, Vec2& uv) const {
  const Located l = locate(hit.prim);
  const SceneView m = meshes_[l.mesh].view();
  if (m.texcoord_indices.empty()) {
    uv = {0, 0};
    return any_texcoords_;
  }
  const std::uint32_t* ti = &m.texcoord_indices[3 * static_cast<std::size_t>(l.triangle)];
  uv = at_hit(hit, m.texcoords[ti[0]], m.texcoords[ti[1]], m.texcoords[ti[2]]);
  return true;
}

namespace {
/// Whether a mesh shades with vertex normals: the file's, or recomputed (smooth).
bool has_vertex_normals(const Scene& m) { return !m.normal_indices.empty() || m.smooth; }
/// Its normals of a frame (FrameData's: the file's or recomputed).
std::size_t normal_count(const Scene& m) { return !m.normal_indices.empty() ? m.frames->normal_count() : m.smooth ? m.vertex_count : 0; }
}  // namespace

void flatten_instances(Scene& scene) {
  if (!scene.instancing) return;
  if (!scene.instancing->soupless) {
    scene.instancing.reset();
    return;
  }
  const std::shared_ptr<const Instancing> inst = scene.instancing;
  bool any_normals = false, any_texcoords = false;
  for (const Scene& m : inst->meshes) {
    any_normals = any_normals || has_vertex_normals(m);
    any_texcoords = any_texcoords || !m.texcoord_indices.empty();
  }
  // Every array the soup holds, each mesh's once per instance, counted
  // before anything is allocated (and reserved to that size).
  std::uint64_t vertices = 0, triangles = 0, normals = 0, texcoords = 0;
  for (const SceneInstance& i : inst->instances) {
    const Scene& m = inst->meshes[i.mesh];
    vertices += m.vertex_count;
    triangles += m.triangle_count();
    normals += normal_count(m);
    texcoords += std::max<std::size_t>(m.texcoords.size(), 1);
  }
  const std::uint64_t bytes = scene_memory_estimate(vertices, triangles, 0) + normals * sizeof(Vec3) * 2 +
                              (any_normals ? triangles * 12 : 0) + (any_texcoords ? triangles * 12 + texcoords * sizeof(Vec2) : 0);
  require_memory(bytes, "the flattened " + std::to_string(inst->instances.size()) + " instances of " + std::to_string(triangles) + " triangles",
                 scene.name);
  for (const std::uint64_t n : {vertices, normals, texcoords})
    if (n > 0xFFFFFFFEu) throw Error(scene.name, 0, "its flattened soup would index more than 2^32 - 2 vertices, normals or coordinates");
  scene.indices.clear();
  scene.material_ids.clear();
  scene.normal_indices.clear();
  scene.texcoords.clear();
  scene.texcoord_indices.clear();
  scene.indices.reserve(3 * triangles);
  scene.material_ids.reserve(triangles);
  if (any_normals) scene.normal_indices.reserve(3 * triangles);
  if (any_texcoords) {
    scene.texcoord_indices.reserve(3 * triangles);
    scene.texcoords.reserve(texcoords);
  }
  std::uint32_t vertex_base = 0, normal_base = 0;
  for (const SceneInstance& i : inst->instances) {
    const Scene& m = inst->meshes[i.mesh];
    for (std::uint32_t v : m.indices) scene.indices.push_back(vertex_base + v);
    scene.material_ids.insert(scene.material_ids.end(), m.material_ids.begin(), m.material_ids.end());
    if (any_normals) {
      // A smooth mesh's normals are FrameData's, by the triangles' own indices.
      const std::vector<std::uint32_t>& ni = !m.normal_indices.empty() ? m.normal_indices : m.indices;
      if (!has_vertex_normals(m)) scene.normal_indices.insert(scene.normal_indices.end(), m.indices.size(), kInvalidId);
      else
        for (std::uint32_t n : ni) scene.normal_indices.push_back(n == kInvalidId ? kInvalidId : normal_base + n);
    }
    if (any_texcoords) {
      // A mesh without coordinates samples at (0, 0), as InstancedFrame::texcoord says.
      const auto tex_base = static_cast<std::uint32_t>(scene.texcoords.size());
      if (m.texcoord_indices.empty()) {
        scene.texcoords.push_back({0, 0});
        scene.texcoord_indices.insert(scene.texcoord_indices.end(), m.indices.size(), tex_base);
      } else {
        scene.texcoords.insert(scene.texcoords.end(), m.texcoords.begin(), m.texcoords.end());
        for (std::uint32_t t : m.texcoord_indices) scene.texcoord_indices.push_back(tex_base + t);
      }
    }
    vertex_base += static_cast<std::uint32_t>(m.vertex_count);
    normal_base += static_cast<std::uint32_t>(normal_count(m));
  }
  scene.vertex_count = vertex_base;
  scene.smooth = false;  // the meshes' normals are in the soup
  // Positions and normals of a frame: each instance's mesh (as FrameData
  // loads it, once per mesh) through its transform.
  auto each = [inst](std::size_t frame, std::vector<Vec3>& out, bool normal) {
    std::vector<Affine> to_world;
    inst->transforms(frame, to_world);
    std::vector<FrameData> meshes;
    meshes.reserve(inst->meshes.size());
    for (const Scene& m : inst->meshes) meshes.emplace_back(m, m.frame_count() > 1 ? frame : 0);
    out.clear();
    for (std::size_t i = 0; i < to_world.size(); ++i) {
      const std::uint32_t mi = inst->instances[i].mesh;
      const SceneView v = meshes[mi].view();
      if (!normal) {
        for (const Vec3& p : v.positions) out.push_back(to_world[i].point(p));
      } else if (has_vertex_normals(inst->meshes[mi])) {
        for (const Vec3& n : v.normals) out.push_back(unit_or_zero(to_world[i].normal(n)));
      }
    }
  };
  scene.frames = std::make_shared<procedural::FunctionFrames>(
      inst->motion->frame_count(), [each](std::size_t f, std::vector<Vec3>& out) { each(f, out, false); }, any_normals ? normal_base : 0,
      [each](std::size_t f, std::vector<Vec3>& out) { each(f, out, true); });
  scene.instancing.reset();
  scene.validate();
}

}  // namespace atracer
