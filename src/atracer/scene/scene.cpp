#include "atracer/scene/scene.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <numbers>

#include "atracer/scene/instanced_frame.h"
#include "atracer/util/error.h"
#include "atracer/util/parse.h"
#include <string>

namespace atracer {

namespace {

/// The first element of v that is bad, or v.size(): a block at a time
/// without a branch per element, which vectorises (the scan of a
/// 6.4M-triangle scene's indices was a loop that stopped at each).
template <class Bad>
std::size_t first_bad(const std::vector<std::uint32_t>& v, Bad bad) {
  constexpr std::size_t kBlock = 4096;
  for (std::size_t b = 0; b < v.size(); b += kBlock) {
    const std::size_t e = std::min(v.size(), b + kBlock);
    bool any = false;
    for (std::size_t i = b; i < e; ++i) any |= bad(v[i]);
    if (any)
      for (std::size_t i = b; i < e; ++i)
        if (bad(v[i])) return i;
  }
  return v.size();
}

/// The checks of one set of triangles (the scene's, or a frame's own):
/// indices within the vertices, a material per triangle, texture and normal
/// indices within theirs. `where` names the frame for a frame's.
void validate_triangles(const std::string& name, const std::string& where, std::size_t vertex_count,
                        const std::vector<std::uint32_t>& indices, const std::vector<std::uint32_t>& material_ids, std::size_t materials,
                        std::size_t texcoords, const std::vector<std::uint32_t>& texcoord_indices,
                        const std::vector<std::uint32_t>& normal_indices, std::size_t normals) {
  if (indices.empty()) throw Error(name, 0, where + "has no triangles");
  if (indices.size() % 3 != 0) throw Error(name, 0, where + "index count is not a multiple of 3");
  if (const std::size_t i = first_bad(indices, [&](std::uint32_t v) { return v >= vertex_count; }); i < indices.size())
    throw Error(name, 0, where + "triangle " + std::to_string(i / 3) + " refers to vertex " + std::to_string(indices[i]) + " of " +
                             std::to_string(vertex_count));
  if (material_ids.size() != indices.size() / 3) throw Error(name, 0, where + "expected one material id per triangle");
  if (const std::size_t i = first_bad(material_ids, [&](std::uint32_t m) { return m >= materials; }); i < material_ids.size())
    throw Error(name, 0, where + "material id " + std::to_string(material_ids[i]) + " out of range");
  if (!texcoord_indices.empty()) {
    if (texcoord_indices.size() != indices.size()) throw Error(name, 0, where + "expected 3 texture-coordinate indices per triangle");
    if (first_bad(texcoord_indices, [&](std::uint32_t t) { return t >= texcoords; }) < texcoord_indices.size())
      throw Error(name, 0, where + "texture-coordinate index out of range");
  }
  if (!normal_indices.empty()) {
    if (normal_indices.size() != indices.size()) throw Error(name, 0, where + "expected 3 normal indices per triangle");
    if (const std::size_t i = first_bad(normal_indices, [&](std::uint32_t v) { return v != kInvalidId && v >= normals; });
        i < normal_indices.size())
      throw Error(name, 0, where + "triangle " + std::to_string(i / 3) + " refers to normal " + std::to_string(normal_indices[i]) +
                               " of " + std::to_string(normals));
  }
}

}  // namespace

void Scene::validate() const {
  if (instancing && instancing->soupless) {
    // Its instances' meshes are its triangles: each checked, its material
    // ids into the scene's materials (which shade them).
    if (!indices.empty() || !topologies.empty()) throw Error(name, 0, "a scene of instances alone stores no triangles of its own");
    if (!frames || frames->frame_count() == 0) throw Error(name, 0, "the scene has no frames");
    if (materials.empty()) throw Error(name, 0, "the scene has no materials");
    // Each mesh's triangles, their material ids into the scene's materials
    // (a mesh need hold no copy of them: a glTF file's meshes times its
    // materials could be billions).
    for (const Scene& m : instancing->meshes) {
      if (!m.frames || m.frames->frame_count() == 0) throw Error(name, 0, "mesh " + quote_token(m.name) + " has no frames");
      if (!m.topologies.empty()) throw Error(name, 0, "mesh " + quote_token(m.name) + ": a mesh's topology cannot change");
      validate_triangles(name, "mesh " + quote_token(m.name) + ": ", m.vertex_count, m.indices, m.material_ids, materials.size(), m.texcoords.size(),
                         m.texcoord_indices, m.normal_indices, m.frames->normal_count());
    }
  } else {
    if (indices.empty()) throw Error(name, 0, "the scene has no triangles");
    if (!frames || frames->frame_count() == 0) throw Error(name, 0, "the scene has no frames");
    if (materials.empty()) throw Error(name, 0, "the scene has no materials");
  }
  if (!indices.empty())
    validate_triangles(name, "", vertex_count, indices, material_ids, materials.size(), texcoords.size(), texcoord_indices, normal_indices,
                     topologies.empty() || !topologies.front() ? frames->normal_count() : topologies.front()->normal_count);
  if (!topologies.empty()) {
    if (topologies.size() != frame_count()) throw Error(name, 0, "expected one topology per frame");
    if (instancing) throw Error(name, 0, "a scene whose topology changes cannot have instances");
    for (std::size_t f = 0; f < topologies.size(); ++f) {
      const FrameTopology* t = topologies[f].get();
      if (!t) throw Error(name, 0, "frame " + std::to_string(f) + " has no topology");
      if (f > 0 && t == topologies[f - 1].get()) continue;
      validate_triangles(name, "frame " + std::to_string(f) + ": ", t->vertex_count, t->indices, t->material_ids, materials.size(),
                         t->texcoords.size(), t->texcoord_indices, t->normal_indices, t->normal_count);
    }
  }
  if (!frame_cameras.empty() && frame_cameras.size() != frame_count())
    throw Error(name, 0, "expected one camera per frame");
  if (has_camera && camera_given) validate_camera(camera, name + ": camera");
  for (std::size_t f = 0; f < frame_cameras.size(); ++f)
    validate_camera(frame_cameras[f], name + ": camera of frame " + std::to_string(f));
}

void Scene::take_topology_of_first_frame() {
  if (topologies.empty()) return;
  const FrameTopology& t = *topologies.front();
  vertex_count = t.vertex_count;
  indices = t.indices;
  material_ids = t.material_ids;
  texcoords = t.texcoords;
  texcoord_indices = t.texcoord_indices;
  normal_indices = t.normal_indices;
  // Kept even where every frame now shares one: each says its frame's
  // normal count, which the frames' source (of the whole sequence) cannot.
}

void Scene::drop_normals() {
  normal_indices.clear();
  std::map<const FrameTopology*, std::shared_ptr<const FrameTopology>> flat;  // each shared topology once
  for (auto& p : topologies) {
    if (p->normal_indices.empty()) continue;
    auto& f = flat[p.get()];
    if (!f) {
      auto copy = std::make_shared<FrameTopology>(*p);
      copy->normal_indices.clear();
      copy->normal_count = 0;
      f = std::move(copy);
    }
    p = f;
  }
}

void Scene::collapse_warnings() {
  std::vector<std::string> order;
  std::map<std::string, std::size_t> count;
  for (std::string& w : warnings)
    if (count[w]++ == 0) order.push_back(std::move(w));
  for (std::string& w : order)
    if (const std::size_t n = count[w]; n > 1) w += " (" + std::to_string(n) + " times)";
  warnings = std::move(order);
}

void Scene::sanitize_materials() {
  auto clamp_colour = [](Vec3& c) {
    bool changed = false;
    for (float* x : {&c.x, &c.y, &c.z})
      if (!(*x >= 0 && *x <= 1e30f)) { *x = std::isfinite(*x) && *x > 0 ? 1e30f : 0.0f; changed = true; }
    return changed;
  };
  for (Material& m : materials) {
    std::string fixed;
    if (clamp_colour(m.diffuse)) fixed += " diffuse colour";
    if (clamp_colour(m.specular)) fixed += " specular colour";
    if (clamp_colour(m.emission)) fixed += " emission";
    if (!(m.opacity >= 0 && m.opacity <= 1)) {
      m.opacity = std::isfinite(m.opacity) && m.opacity > 1 ? 1.0f : (std::isfinite(m.opacity) ? 0.0f : 1.0f);
      fixed += " opacity";
    }
    if (!(m.ior > 0 && m.ior <= 1e6f)) {
      if (m.opacity < 1) fixed += " index of refraction";  // only transparent materials use it
      m.ior = 1.0f;
    }
    if (!std::isfinite(m.shininess) || m.shininess < 0) { m.shininess = 0; fixed += " shininess"; }
    if (!fixed.empty()) warnings.push_back(name + ": material '" + m.name + "': out-of-range" + fixed + " clamped to a renderable value");
  }
}

std::string positions_out_of_range(std::span<const Vec3> positions) {
  BBox box;
  for (std::size_t v = 0; v < positions.size(); ++v) {
    const Vec3 p = positions[v];
    if (!is_finite(p)) return "vertex " + std::to_string(v) + " is not finite";
    if (std::fabs(p.x) > kMaxVertexCoordinate || std::fabs(p.y) > kMaxVertexCoordinate || std::fabs(p.z) > kMaxVertexCoordinate)
      return "vertex " + std::to_string(v) + " lies beyond +-1e10, where the single-precision triangle test overflows";
    box.extend(p);
  }
  if (positions.empty()) return "";
  const Vec3 e = box.hi - box.lo;
  const float extent = std::max({e.x, e.y, e.z});
  if (extent > 0 && extent < kMinSceneExtent) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.3g", static_cast<double>(extent));
    return std::string("the scene is only ") + buf +
           " across, below 1e-9, where the single-precision triangle test loses its precision (scale it up)";
  }
  return "";
}

void validate_camera(const Camera& c, const std::string& where) {
  auto in_range = [&](const Vec3& v) {
    return std::fabs(v.x) <= kMaxRayCoordinate && std::fabs(v.y) <= kMaxRayCoordinate &&
           std::fabs(v.z) <= kMaxRayCoordinate;  // false for NaN
  };
  if (!in_range(c.eye)) throw Error(where + ": the eye is not a finite point within 1e12");
  if (!in_range(c.look_at)) throw Error(where + ": the look-at point is not a finite point within 1e12");
  if (!in_range(c.up)) throw Error(where + ": the up vector is not finite");
  if (!(c.fov_y > 0 && c.fov_y < 180)) throw Error(where + ": the field of view must be in (0, 180) degrees");
  // The same arithmetic as the pinhole camera's basis, in float.
  const Vec3 d = c.eye - c.look_at;
  if (!(dot(d, d) > 0) || !is_finite(normalize(d))) throw Error(where + ": the eye and the look-at point coincide");
  const Vec3 w = normalize(d);
  const float ul = length(c.up);
  if (!(ul > 1e-18f) || !std::isfinite(ul)) throw Error(where + ": the up vector is zero or too short");
  const Vec3 side = cross(c.up * (1.0f / ul), w);
  if (!(length(side) > 1e-6f) || !is_finite(normalize(side)))
    throw Error(where + ": the up vector is parallel to the view direction");
}

FrameData::FrameData(const Scene& scene, std::size_t frame) { load(scene, frame); }

void FrameData::load(const Scene& scene, std::size_t frame) {
  try {
    load_checked(scene, frame);
  } catch (...) {
    // Nothing half-loaded stays: an empty frame (no positions, no triangles),
    // not new positions under the last frame's indices.
    static const std::vector<std::uint32_t> kNone;
    static const std::vector<Vec2> kNoCoordinates;
    positions_.clear();
    normals_.clear();
    indices_ = material_ids_ = texcoord_indices_ = &kNone;
    texcoords_ = &kNoCoordinates;
    normal_indices_ = nullptr;
    frame_ = SceneView::kNoFrame;
    instanced_.reset();
    throw;
  }
}

void FrameData::load_checked(const Scene& scene, std::size_t frame) {
  if (frame >= scene.frame_count())
    throw Error(scene.name, 0, "frame " + std::to_string(frame) + " does not exist (the scene has " +
                                   std::to_string(scene.frame_count()) + " frames)");
  const FrameTopology* topo = scene.topology_at(frame);
  const std::size_t vertex_count = topo ? topo->vertex_count : scene.vertex_count;
  scene.frames->positions(frame, positions_);
  if (positions_.size() != vertex_count)
    throw Error(scene.name, 0, "frame " + std::to_string(frame) + " has " + std::to_string(positions_.size()) +
                                   " vertices, expected " + std::to_string(vertex_count));
  // Every source's positions as they come out, after transforms and keyframes (an AFF
  // scale of 3e38 makes inf of finite vertices): no structure can bound inf or NaN,
  // and outside kMaxVertexCoordinate and kMinSceneExtent the triangle tests fail.
  if (const std::string bad = positions_out_of_range(positions_); !bad.empty())
    throw Error(scene.name, 0, "frame " + std::to_string(frame) + ": " + bad +
                                   (bad.starts_with("vertex") && bad.ends_with("finite") ? " (after its transforms and animation)" : ""));
  indices_ = topo ? &topo->indices : &scene.indices;
  material_ids_ = topo ? &topo->material_ids : &scene.material_ids;
  texcoord_indices_ = topo ? &topo->texcoord_indices : &scene.texcoord_indices;
  texcoords_ = topo ? &topo->texcoords : &scene.texcoords;
  frame_ = frame;
  normal_indices_ = nullptr;
  const std::vector<std::uint32_t>& normal_indices = topo ? topo->normal_indices : scene.normal_indices;
  if (!normal_indices.empty()) {
    scene.frames->normals(frame, normals_);
    const std::size_t expected = topo ? topo->normal_count : scene.frames->normal_count();
    if (normals_.size() != expected)
      throw Error(scene.name, 0, "frame " + std::to_string(frame) + " has " + std::to_string(normals_.size()) +
                                     " normals, expected " + std::to_string(expected));
    for (Vec3& n : normals_) n = unit_or_zero(n);  // a zero or non-finite normal becomes 0 (facet normal)
    normal_indices_ = &normal_indices;
  } else if (scene.smooth) {
    compute_vertex_normals(positions_, *indices_, normals_);
    normal_indices_ = indices_;
  } else {
    normals_.clear();
  }
  if (scene.instancing && scene.instancing->soupless) {
    if (!instanced_ || instanced_.use_count() > 1) instanced_ = std::make_shared<InstancedFrame>();
    instanced_->load(scene, frame);
  } else {
    instanced_.reset();
  }
}

std::size_t Scene::world_triangle_count() const {
  return instancing && instancing->soupless ? instancing->instanced_triangles() : triangle_count();
}

std::size_t SceneView::world_triangle_count() const { return instanced ? instanced->triangle_count() : triangle_count(); }

BBox SceneView::bounds() const {
  if (instanced) return instanced->bounds();
  BBox b;
  for (std::uint32_t i : indices) b.extend(positions[i]);
  return b;
}

void compute_vertex_normals(std::span<const Vec3> positions, std::span<const std::uint32_t> indices, std::vector<Vec3>& out) {
  out.assign(positions.size(), Vec3{0, 0, 0});
  for (std::size_t t = 0; t + 2 < indices.size(); t += 3) {
    const Vec3 n = cross(positions[indices[t + 1]] - positions[indices[t]], positions[indices[t + 2]] - positions[indices[t]]);
    if (!is_finite(n)) continue;
    for (std::size_t k = 0; k < 3; ++k) out[indices[t + k]] = out[indices[t + k]] + n;
  }
  for (Vec3& n : out) n = unit_or_zero(n);
}

namespace {
/// Half the box's diagonal; for a point (or nearly one) as much as keeps the
/// eye a few ulps of the centre away from it. (A floor of 1e-6 put the
/// camera of a scene 1e-8 across so far off that it saw nothing.)
float framing_radius(const BBox& box) {
  const float magnitude = max_component(max(box.hi, -box.lo));
  return std::max({0.5f * length(box.extent()), 0.5f * kMinSceneExtent, 1e-6f * magnitude});
}
}  // namespace

Camera frame_box(const BBox& box, float fov_y) {
  Camera c;
  const Vec3 center = box.center();
  const float radius = framing_radius(box);
  const float half = 0.5f * fov_y * std::numbers::pi_v<float> / 180.0f;
  const float dist = radius / std::sin(half) * 1.05f;
  const Vec3 dir = normalize(Vec3{0.35f, 0.3f, 1.0f});
  c.eye = center + dir * dist;
  c.look_at = center;
  c.up = {0.0f, 1.0f, 0.0f};
  c.fov_y = fov_y;
  return c;
}

PointLight light_for(const BBox& box, const Camera& camera) {
  PointLight l;
  const float radius = framing_radius(box);
  const Vec3 fwd = normalize(camera.look_at - camera.eye);
  const Vec3 right = normalize(cross(fwd, camera.up));
  l.position = camera.eye + (right * 0.8f + camera.up * 1.5f) * radius;
  return l;
}

void ensure_camera_and_light(Scene& scene) {
  if (scene.has_camera && scene.has_light) return;
  const FrameData frame(scene, 0);
  const BBox box = frame.view().bounds();
  // Not validated here: query and info need no camera; render() checks the one it uses.
  if (!scene.has_camera) {
    scene.camera = frame_box(box);
    scene.has_camera = true;
    scene.camera_given = false;
  }
  if (!scene.has_light) { scene.light = light_for(box, scene.camera); scene.has_light = true; }
}

}  // namespace atracer
