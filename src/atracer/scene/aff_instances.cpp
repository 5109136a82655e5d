// An AFF scene's meshes and instances (aff_instances.h).
#include "atracer/scene/aff_instances.h"

#include <bit>
#include <cstring>
#include <map>
#include <string>
#include <unordered_map>
#include <utility>

#include "atracer/util/error.h"

namespace atracer::aff {
namespace {

/// The anchors' world transforms, one per instance, evaluated per frame.
class AnchorMotion final : public InstanceMotion {
 public:
  AnchorMotion(std::shared_ptr<const AffFrames> frames, std::vector<std::uint32_t> anchors)
      : frames_(std::move(frames)), anchors_(std::move(anchors)) {}
  std::size_t frame_count() const override { return frames_->frame_count(); }
  void transforms(std::size_t frame, std::vector<Affine>& out) const override {
    const std::vector<Affine> world = frames_->worlds(frames_->time(frame));
    out.resize(anchors_.size());
    for (std::size_t i = 0; i < anchors_.size(); ++i) out[i] = world[anchors_[i]];
  }

 private:
  std::shared_ptr<const AffFrames> frames_;
  std::vector<std::uint32_t> anchors_;
};

/// An anchor's `tpa` triangles in its space, three vertices each, per frame.
class PatchFrames final : public FrameSource {
 public:
  PatchFrames(std::shared_ptr<const AffFrames> frames, std::vector<std::uint32_t> patches, std::vector<Affine> to_anchor)
      : frames_(std::move(frames)), patches_(std::move(patches)), to_anchor_(std::move(to_anchor)) {}
  std::size_t frame_count() const override { return frames_->frame_count(); }
  void positions(std::size_t frame, std::vector<Vec3>& out) const override {
    const float t = frames_->time(frame);
    out.resize(3 * patches_.size());
    for (std::size_t k = 0; k < patches_.size(); ++k) {
      Vec3 p[3], n[3];
      frames_->animated()[patches_[k]].at(t, p, n);
      for (std::size_t v = 0; v < 3; ++v) out[3 * k + v] = to_anchor_[k].point(p[v]);
    }
  }

 private:
  std::shared_ptr<const AffFrames> frames_;
  std::vector<std::uint32_t> patches_;  // indices into AffFrames::animated()
  std::vector<Affine> to_anchor_;       // each patch's node to its anchor
};

std::uint64_t content_hash(const std::vector<Vec3>& positions, const std::vector<std::uint32_t>& indices) {
  std::uint64_t h = 1469598103934665603ull;  // FNV-1a over the bytes' words
  const auto mix = [&h](std::uint32_t w) { h = (h ^ w) * 1099511628211ull; };
  for (const Vec3& p : positions) { mix(std::bit_cast<std::uint32_t>(p.x)); mix(std::bit_cast<std::uint32_t>(p.y)); mix(std::bit_cast<std::uint32_t>(p.z)); }
  for (const std::uint32_t i : indices) mix(i);
  return h;
}

bool same_positions(const std::vector<Vec3>& a, const std::vector<Vec3>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(Vec3)) == 0);
}

Scene mesh_scene(std::string name, std::size_t vertex_count, std::vector<std::uint32_t> indices, std::shared_ptr<const FrameSource> frames) {
  Scene m;
  m.name = std::move(name);
  m.vertex_count = vertex_count;
  m.indices = std::move(indices);
  m.material_ids.assign(m.indices.size() / 3, 0);  // shading reads the soup's materials
  m.materials = {Material{}};
  m.frames = std::move(frames);
  m.validate();
  return m;
}

}  // namespace

std::shared_ptr<const Instancing> aff_instances(const Scene& flat, const std::shared_ptr<const AffFrames>& frames,
                                                const std::vector<std::uint32_t>& triangle_node) {
  const std::vector<Node>& nodes = frames->nodes();
  const std::size_t triangles = flat.triangle_count();
  ATRACER_CHECK(triangle_node.size() == triangles, "one transform node per triangle");

  // Each node's anchor (itself where it is animated, else its parent's; the
  // root anchors the still part) and its transform into the anchor's space.
  std::vector<std::uint32_t> anchor(nodes.size());
  std::vector<Affine> to_anchor(nodes.size());
  for (std::size_t k = 0; k < nodes.size(); ++k) {
    const Node& n = nodes[k];
    if (k == 0 || n.anim || n.parent < 0) {
      anchor[k] = static_cast<std::uint32_t>(k);
      continue;  // to_anchor stays the identity (the root's local transform is)
    }
    const auto p = static_cast<std::size_t>(n.parent);
    anchor[k] = anchor[p];
    to_anchor[k] = to_anchor[p] * n.local;
  }

  // The groups: (anchor, whether tpa), each its triangles in the soup's order.
  std::vector<std::int64_t> patch_of(triangles, -1);
  for (std::size_t a = 0; a < frames->animated().size(); ++a) patch_of[frames->animated()[a].triangle] = static_cast<std::int64_t>(a);
  std::map<std::pair<std::uint32_t, bool>, std::vector<std::uint32_t>> groups;
  for (std::size_t t = 0; t < triangles; ++t)
    groups[{anchor[triangle_node[t]], patch_of[t] >= 0}].push_back(static_cast<std::uint32_t>(t));
  if (groups.size() == 1 && groups.begin()->first == std::pair<std::uint32_t, bool>{0, false}) return nullptr;
  // An anchor whose world transform cannot be inverted at some frame (keys
  // that scale an object from nothing) cannot place rays in its space: such
  // a scene stays a soup, which traces those frames as flat triangles.
  for (std::size_t f = 0; f < frames->frame_count(); ++f) {
    const std::vector<Affine> world = frames->worlds(frames->time(f));
    for (const auto& [key, tris] : groups) {
      Affine inverse;
      if (key.first != 0 && !world[key.first].inverse(inverse)) return nullptr;
    }
  }

  auto inst = std::make_shared<Instancing>();
  std::vector<std::uint32_t> anchors;
  std::vector<std::vector<Vec3>> still_positions;  // the static meshes', for sharing
  std::unordered_multimap<std::uint64_t, std::uint32_t> by_content;
  std::vector<std::uint32_t> local(flat.vertex_count, kInvalidId);
  const std::vector<Vec3>& object = frames->object();
  for (const auto& [key, tris] : groups) {
    const auto [a, patches] = key;
    const std::string name = flat.name + (a == 0 ? ": the still part" : ": transform 'x " + nodes[a].animation + "'") +
                             (patches ? " (tpa)" : "");
    std::uint32_t mesh = 0;
    if (patches) {
      std::vector<std::uint32_t> which, indices;
      std::vector<Affine> rel;
      for (const std::uint32_t t : tris) {
        which.push_back(static_cast<std::uint32_t>(patch_of[t]));
        rel.push_back(to_anchor[triangle_node[t]]);
        for (std::uint32_t v = 0; v < 3; ++v) indices.push_back(static_cast<std::uint32_t>(indices.size()));
      }
      const std::size_t n = indices.size();
      inst->meshes.push_back(mesh_scene(name, n, std::move(indices), std::make_shared<PatchFrames>(frames, std::move(which), std::move(rel))));
      still_positions.emplace_back();
      mesh = static_cast<std::uint32_t>(inst->meshes.size() - 1);
    } else {
      // The group's vertices, numbered in the order its triangles use them.
      std::vector<Vec3> positions;
      std::vector<std::uint32_t> indices;
      indices.reserve(3 * tris.size());
      std::vector<std::uint32_t> used;
      for (const std::uint32_t t : tris) {
        const Affine& rel = to_anchor[triangle_node[t]];
        for (std::size_t c = 0; c < 3; ++c) {
          const std::uint32_t v = flat.indices[3 * t + c];
          if (local[v] == kInvalidId) {
            local[v] = static_cast<std::uint32_t>(positions.size());
            positions.push_back(rel.point(object[v]));
            used.push_back(v);
          }
          indices.push_back(local[v]);
        }
      }
      for (const std::uint32_t v : used) local[v] = kInvalidId;  // a vertex of two groups is copied into each
      const std::uint64_t h = content_hash(positions, indices);
      bool shared = false;
      for (auto [it, end] = by_content.equal_range(h); it != end && !shared; ++it) {
        const Scene& m = inst->meshes[it->second];
        if (m.indices == indices && same_positions(still_positions[it->second], positions)) { mesh = it->second; shared = true; }
      }
      if (!shared) {
        const std::size_t n = positions.size();
        still_positions.push_back(positions);
        inst->meshes.push_back(mesh_scene(name, n, std::move(indices),
                                          StoredFrames::one(std::move(positions))));
        mesh = static_cast<std::uint32_t>(inst->meshes.size() - 1);
        by_content.emplace(h, mesh);
      }
    }
    inst->instances.push_back({mesh});
    anchors.push_back(a);
    inst->soup_triangle.insert(inst->soup_triangle.end(), tris.begin(), tris.end());
  }
  bool identity = true;
  for (std::size_t t = 0; t < inst->soup_triangle.size() && identity; ++t) identity = inst->soup_triangle[t] == t;
  if (identity) inst->soup_triangle.clear();
  inst->motion = std::make_shared<AnchorMotion>(frames, std::move(anchors));
  inst->finish(flat);
  return inst;
}

}  // namespace atracer::aff
