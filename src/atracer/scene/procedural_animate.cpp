// The procedural animations of a loaded mesh (--animate KIND[:N[:SEED]]):
// explode, rigid and deform (procedural.h); the generated scenes are
// procedural.cpp.
#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <set>
#include <functional>

#include "atracer/core/affine.h"
#include "atracer/scene/procedural.h"

#include "atracer/scene/instanced_frame.h"
#include "atracer/scene/instancing.h"
#include "atracer/scene/procedural_util.h"
#include "atracer/util/error.h"
#include "atracer/util/memory.h"
#include "atracer/util/parse.h"
#include "atracer/util/rng.h"

namespace atracer {

using procedural::FunctionFrames;
using procedural::kPi;
using procedural::kTwoPi;
using procedural::random_unit;
using procedural::rotate;

namespace {
/// The file's normals belong to its own frames: a procedural animation shades
/// with normals recomputed from each new frame instead (smooth), or flat;
/// and it moves frame 0's triangles (a topology of every frame is dropped).
Scene without_file_normals(const Scene& base_in) {
  Scene base = base_in;
  // Frame 0 is what the animation moves: its triangles alone.
  if (!base.topologies.empty()) {
    base.take_topology_of_first_frame();
    base.topologies.clear();  // the animation's frames are its own
  }
  if (!base.normal_indices.empty()) {
    base.drop_normals();
    base.smooth = true;
  }
  return base;
}
}  // namespace

Scene make_explode(const Scene& base_in, unsigned frames, std::uint64_t seed) {
  const Scene base = without_file_normals(base_in);
  if (frames == 0) throw Error("explode: frame count must be positive");
  const FrameData f0(base, 0);
  const SceneView view = f0.view();
  const std::size_t n = base.triangle_count();
  Scene scene = base;
  scene.instancing.reset();  // the animation moves the soup: its triangles are no longer the instances'
  scene.name = base.name + " (explode)";
  scene.frame_cameras.clear();
  scene.vertex_count = 3 * n;
  scene.texcoord_indices = base.texcoord_indices;
  scene.indices.resize(3 * n);
  for (std::size_t i = 0; i < 3 * n; ++i) scene.indices[i] = static_cast<std::uint32_t>(i);

  const BBox box = view.bounds();
  const float scale = 0.5f * length(box.extent());
  const Vec3 center = box.center();
  struct Piece { Vec3 centroid, offsets[3], vel, axis; float spin; };
  std::vector<Piece> pieces(n);
  Rng rng(seed);
  for (std::size_t i = 0; i < n; ++i) {
    const Triangle t = view.triangle(i);
    Piece& p = pieces[i];
    p.centroid = t.centroid();
    p.offsets[0] = t.p0 - p.centroid; p.offsets[1] = t.p1 - p.centroid; p.offsets[2] = t.p2 - p.centroid;
    const Vec3 out = p.centroid - center;
    const float d = length(out);
    const Vec3 radial = d > 0 ? out / d : random_unit(rng);
    p.vel = (radial * rng.uniform(0.8f, 1.2f) + random_unit(rng) * 0.15f) * scale;
    p.axis = random_unit(rng);
    p.spin = rng.uniform(-4.0f, 4.0f);
  }
  const float duration = static_cast<float>(std::max(frames, 2u) - 1);
  const Vec3 gravity{0.0f, -0.6f * scale, 0.0f};
  scene.frames = std::make_shared<FunctionFrames>(frames, [pieces, duration, gravity](std::size_t frame, std::vector<Vec3>& out) {
    out.resize(3 * pieces.size());
    // The blast accelerates (mostly radially): displacement and spin grow with
    // t^3, so the mesh is recognisable in the first half and single triangles
    // in the second (as the thesis's exploding dragon).
    const float t = static_cast<float>(frame) / duration;  // 0 .. 1
    const float e = t * t * t;
    for (std::size_t i = 0; i < pieces.size(); ++i) {
      const Piece& p = pieces[i];
      const Vec3 c = p.centroid + p.vel * e + gravity * (0.5f * e * e);
      for (int k = 0; k < 3; ++k) out[3 * i + k] = c + rotate(p.offsets[k], p.axis, p.spin * e);
    }
  });
  scene.validate();
  return scene;
}

namespace {

/// A copy of `base` in which every triangle has its own three vertices (frame 0 positions).
Scene deindexed(const Scene& base, std::vector<Triangle>& tris) {
  const FrameData f0(base, 0);
  const std::size_t n = base.triangle_count();
  tris.resize(n);
  for (std::size_t i = 0; i < n; ++i) tris[i] = f0.view().triangle(i);
  Scene scene = base;
  scene.instancing.reset();  // the animation moves the soup: its triangles are no longer the instances'
  scene.frame_cameras.clear();
  scene.vertex_count = 3 * n;
  scene.indices.resize(3 * n);
  for (std::size_t i = 0; i < 3 * n; ++i) scene.indices[i] = static_cast<std::uint32_t>(i);
  return scene;
}

}  // namespace

Scene make_rigid(const Scene& base_in, unsigned frames, std::uint64_t seed, unsigned parts) {
  const Scene base = without_file_normals(base_in);
  if (frames == 0 || parts == 0) throw Error("rigid: frame and part counts must be positive");
  std::vector<Triangle> tris;
  Scene scene = deindexed(base, tris);
  scene.name = base.name + " (rigid)";
  BBox box;
  for (const Triangle& t : tris) box.extend(t.bounds());
  const float size = length(box.extent());
  Rng rng(seed);
  struct Part { Vec3 centre, axis, drift; float spin, phase; };
  std::vector<Part> ps(parts);
  for (Part& p : ps) {
    p.centre = tris[rng.below(static_cast<std::uint32_t>(tris.size()))].centroid();
    p.axis = random_unit(rng);
    p.drift = random_unit(rng) * (0.15f * size);
    p.spin = rng.uniform(1.0f, 3.0f);
    p.phase = rng.uniform(0.0f, 6.28f);
  }
  // Each triangle joins the nearest centre if it lies within the radius; -1 stays still.
  const float radius = 0.2f * size;
  std::vector<int> part_of(tris.size(), -1);
  for (std::size_t i = 0; i < tris.size(); ++i) {
    float best = radius;
    for (std::size_t k = 0; k < ps.size(); ++k) {
      const float d = length(tris[i].centroid() - ps[k].centre);
      if (d < best) { best = d; part_of[i] = static_cast<int>(k); }
    }
  }
  const float duration = static_cast<float>(std::max(frames, 2u) - 1);
  scene.frames = std::make_shared<FunctionFrames>(frames, [tris, ps, part_of, duration](std::size_t frame, std::vector<Vec3>& out) {
    out.resize(3 * tris.size());
    const float t = static_cast<float>(frame) / duration;  // 0 .. 1
    for (std::size_t i = 0; i < tris.size(); ++i) {
      const Triangle& tri = tris[i];
      const Vec3 corners[3] = {tri.p0, tri.p1, tri.p2};
      if (part_of[i] < 0) {
        for (int k = 0; k < 3; ++k) out[3 * i + k] = corners[k];
        continue;
      }
      const Part& p = ps[static_cast<std::size_t>(part_of[i])];
      const float angle = p.spin * kPi * t;
      const Vec3 offset = p.drift * std::sin(kPi * t + p.phase) - p.drift * std::sin(p.phase);
      for (int k = 0; k < 3; ++k) out[3 * i + k] = p.centre + offset + rotate(corners[k] - p.centre, p.axis, angle);
    }
  });
  scene.validate();

  // The objects: the still triangles and each part, a mesh each at its
  // frame-0 place, under one instance each (the still one's the identity,
  // a part's its motion: translate(centre + offset) rotate translate(-centre)).
  auto inst = std::make_shared<Instancing>();
  std::vector<int> groups;  // -1 (still), then the parts with triangles
  for (int k = -1; k < static_cast<int>(parts); ++k)
    if (std::find(part_of.begin(), part_of.end(), k) != part_of.end()) groups.push_back(k);
  for (const int k : groups) {
    Scene m;
    m.name = scene.name + (k < 0 ? " still part" : " part " + std::to_string(k));
    std::vector<Vec3> pos;
    for (std::size_t i = 0; i < tris.size(); ++i) {
      if (part_of[i] != k) continue;
      inst->soup_triangle.push_back(static_cast<std::uint32_t>(i));
      pos.insert(pos.end(), {tris[i].p0, tris[i].p1, tris[i].p2});
    }
    m.vertex_count = pos.size();
    m.indices.resize(pos.size());
    for (std::size_t v = 0; v < pos.size(); ++v) m.indices[v] = static_cast<std::uint32_t>(v);
    m.material_ids.assign(pos.size() / 3, 0);
    m.materials = {Material{}};
    m.frames = StoredFrames::one(std::move(pos));
    m.validate();
    inst->meshes.push_back(std::move(m));
    inst->instances.push_back({static_cast<std::uint32_t>(inst->meshes.size() - 1)});
  }
  inst->motion = std::make_shared<FunctionMotion>(frames, [ps, groups, duration](std::size_t frame, std::vector<Affine>& out) {
    out.assign(groups.size(), Affine{});
    const float t = static_cast<float>(frame) / duration;
    for (std::size_t g = 0; g < groups.size(); ++g) {
      if (groups[g] < 0) continue;
      const Part& p = ps[static_cast<std::size_t>(groups[g])];
      const Vec3 offset = p.drift * std::sin(kPi * t + p.phase) - p.drift * std::sin(p.phase);
      out[g] = Affine::translate(p.centre + offset) * Affine::rotate(p.axis, p.spin * kPi * t) * Affine::translate(p.centre * -1.0f);
    }
  });
  inst->finish(scene);
  scene.instancing = std::move(inst);
  return scene;
}

Scene make_deform(const Scene& base_in, unsigned frames, std::uint64_t seed) {
  const Scene base = without_file_normals(base_in);
  if (frames == 0) throw Error("deform: frame count must be positive");
  const FrameData f0(base, 0);
  std::vector<Vec3> rest(f0.view().positions.begin(), f0.view().positions.end());
  Scene scene = base;
  scene.instancing.reset();  // the animation moves the soup: its triangles are no longer the instances'
  scene.name = base.name + " (deform)";
  scene.frame_cameras.clear();
  const BBox box = f0.view().bounds();
  Rng rng(seed);
  const float twist = rng.uniform(0.4f, 0.8f);   // radians at the top, at the peak
  const float wave = rng.uniform(0.03f, 0.06f) * length(box.extent());
  const float k = rng.uniform(1.5f, 3.0f) * kTwoPi / std::max(length(box.extent()), 1e-6f);
  const Vec3 c = box.center();
  const float y0 = box.lo.y, h = std::max(box.extent().y, 1e-6f);
  const float duration = static_cast<float>(std::max(frames, 2u) - 1);
  scene.frames = std::make_shared<FunctionFrames>(frames, [rest, c, y0, h, twist, wave, k, duration](std::size_t frame, std::vector<Vec3>& out) {
    out.resize(rest.size());
    const float t = static_cast<float>(frame) / duration;
    const float amount = std::sin(kPi * t);  // 0 at both ends, 1 in the middle
    for (std::size_t i = 0; i < rest.size(); ++i) {
      const Vec3 p = rest[i];
      const float a = twist * amount * (p.y - y0) / h;
      const float ca = std::cos(a), sa = std::sin(a);
      const float dx = p.x - c.x, dz = p.z - c.z;
      Vec3 q{c.x + ca * dx - sa * dz, p.y, c.z + sa * dx + ca * dz};
      q.y += wave * amount * std::sin(k * (p.x + p.z) - kTwoPi * t);
      out[i] = q;
    }
  });
  scene.validate();
  return scene;
}

Scene make_animation(const Scene& base, const std::string& kind, unsigned frames, std::uint64_t seed) {
  if (base.instancing && base.instancing->soupless) {  // a forest: its soup, where it fits
    Scene flat = base;
    flatten_instances(flat);
    return make_animation(flat, kind, frames, seed);
  }
  if (kind == "explode") return make_explode(base, frames, seed);
  if (kind == "rigid") return make_rigid(base, frames, seed);
  if (kind == "deform") return make_deform(base, frames, seed);
  throw Error("unknown animation " + quote_token(kind) + " (known: explode, rigid, deform)");
}

}  // namespace atracer
