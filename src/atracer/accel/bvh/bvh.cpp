#include "atracer/accel/bvh/bvh.h"

#include <cstdio>

#include "atracer/core/box_test.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/accel/common/tree_check.h"
#include "atracer/util/error.h"

namespace atracer {

void Bvh::build(const SceneView& scene, const BuildConfig& config) {
  take_config(config);
  config_ = config;
  const std::size_t n = scene.triangle_count();
  make_prim_refs(scene, config.threads, scratch_.prims);
  build_binned_sah(scratch_.prims, config, tree_, &scratch_);
  tris_.resize(n);
  slot_of_.clear();  // the leaf order changed: refit maps it again
  load_triangles(scene, false);
  sah_cost_ = atracer::sah_cost(tree_, config);
}

void Bvh::load_triangles(const SceneView& scene, bool refit) {
  const std::size_t n = tris_.size();
  if (refit && slot_of_.size() != n) {
    // The inverse of prim_ids, if it is a permutation (a loaded file's need
    // not be: then refit gathers in leaf order, as a build does).
    slot_of_.assign(n, kInvalidId);
    for (std::size_t i = 0; i < n; ++i) {
      std::uint32_t& s = slot_of_[tree_.prim_ids[i]];
      if (s != kInvalidId) {
        slot_of_.clear();
        break;
      }
      s = static_cast<std::uint32_t>(i);
    }
  }
  if (refit && slot_of_.size() == n) {
    // A refit: triangles in id order, each stored at its leaf position. The
    // view is read in its own order and the scattered part is the stores,
    // which need not wait (the leaf-order gather below waits on an index
    // triple, then on three vertices, for every triangle).
    parallel_chunks(n, threads_, [&](std::size_t begin, std::size_t end) {
      for (std::size_t id = begin; id < end; ++id) tris_[slot_of_[id]] = scene.triangle(id);
    }, 8192);
    return;
  }
  // A build: in parallel chunks of leaf order, prefetching the triangles
  // ahead (the gather, not the arithmetic, limits it).
  const std::uint32_t* ids = tree_.prim_ids.data();
  parallel_chunks(tris_.size(), threads_, [&](std::size_t begin, std::size_t end) {
    constexpr std::size_t kIndexAhead = 64, kVertexAhead = 32;  // triangles
    for (std::size_t i = begin; i < end; ++i) {
      if (i + kIndexAhead < end) prefetch_indices(scene, ids[i + kIndexAhead]);
      if (i + kVertexAhead < end) prefetch_vertices(scene, ids[i + kVertexAhead]);
      tris_[i] = scene.triangle(ids[i]);
    }
  }, 4096);
}

void Bvh::refit(const SceneView& scene) {
  ATRACER_CHECK(scene.triangle_count() == tris_.size(), "refit needs the topology of the last build");
  // Triangles in id order (load_triangles): measured faster here than the
  // slot-order walk of SlotCorners that the SoA packs use, since the view is
  // read in its own order and each store is one contiguous triangle.
  if (const std::size_t used = used_vertices_.of(scene.indices); used > scene.positions.size())
    throw Error("refit needs the topology of the last build: its triangles use vertex " + std::to_string(used - 1) +
                ", the scene has " + std::to_string(scene.positions.size()) + " vertices");
  load_triangles(scene, true);
  // Children follow their parents in the array: a reverse sweep is a post-order.
  SahSum sah{cost_traversal_, cost_intersect_};
  for (std::size_t k = tree_.nodes.size(); k-- > 0;) {
    BvhNode& node = tree_.nodes[k];
    if (node.is_leaf()) {
      BBox b;
      for (std::uint32_t i = node.first; i < node.first + node.count; ++i) b.extend(conservative_bounds(tris_[i]));
      node.bounds = b;
      sah.leaf(b, node.count);
    } else {
      node.bounds = merge(tree_.nodes[node.first].bounds, tree_.nodes[node.first + 1].bounds);
      sah.inner(node.bounds);
    }
  }
  sah_cost_ = tree_.nodes.empty() ? 0.0 : sah.cost(tree_.nodes[0].bounds);
}

void Bvh::save(BlobWriter& out) const {
  out.array(tree_.nodes);
  out.array(tree_.prim_ids);  // the triangle copies come from the scene again on load
  out.pod<std::uint64_t>(tree_.leaves);
}

void Bvh::load(BlobReader& in, const BuildConfig& config, const SceneView& view) {
  const auto triangles = static_cast<std::uint32_t>(view.triangle_count());
  take_config(config);
  config_ = config;
  in.array(tree_.nodes, "the BVH nodes");
  in.array(tree_.prim_ids, "the triangle order");
  tree_.leaves = in.pod<std::uint64_t>("the leaf count");
  if (tree_.prim_ids.size() != triangles)
    throw in.corrupt("the BVH orders " + std::to_string(tree_.prim_ids.size()) + " triangles of " + std::to_string(triangles));
  tris_.resize(triangles);
  slot_of_.clear();
  for (std::size_t i = 0; i < triangles; ++i) {
    const std::uint32_t id = tree_.prim_ids[i];
    if (id >= triangles) throw in.corrupt("triangle " + std::to_string(id) + " of " + std::to_string(triangles));
    tris_[i] = view.triangle(id);
  }
  if (triangles && tree_.nodes.empty()) throw in.corrupt("a BVH over triangles has no nodes");
  tree_.depth = check_tree(in, tree_.nodes.size(), kBinaryStackSize, [&](std::uint32_t k, auto&& child) {
    const BvhNode& node = tree_.nodes[k];
    if (node.is_leaf()) {
      if (node.first > triangles || node.count > triangles - node.first) throw in.corrupt("a leaf's triangles are out of range");
    } else {
      child(node.first);
      child(std::uint64_t{node.first} + 1);
    }
  });
}

template <bool AnyHit, bool Watertight>
bool Bvh::traverse(Ray& ray, Hit* hit, TraversalStats* stats) const {
  ATRACER_COUNT(stats, rays, 1);
  if (tree_.nodes.empty()) return false;
  const BvhNode* nodes = tree_.nodes.data();
  const RayPrecomp rp = box_ray<Watertight>(ray, nodes[0].bounds);
  const ShearedRay sheared = Watertight ? ShearedRay(ray) : ShearedRay();
  float t_root;
  float t_cull = ray.tmax * kCullPad;  // see kCullPad
  if (!intersect_box(nodes[0].bounds, rp, ray.tmin, t_cull, t_root)) return false;

  struct Entry { std::uint32_t node; float t_near; };
  Entry stack[kBinaryStackSize];
  unsigned sp = 0;
  std::uint32_t current = 0;
  bool found = false;
  for (;;) {
    ATRACER_COUNT(stats, nodes_visited, 1);
    const BvhNode& node = nodes[current];
    if (!node.is_leaf()) {
      float t0, t1;
      const bool h0 = intersect_box(nodes[node.first].bounds, rp, ray.tmin, t_cull, t0);
      const bool h1 = intersect_box(nodes[node.first + 1].bounds, rp, ray.tmin, t_cull, t1);
      if (h0 && h1) {
        const bool swap = t1 < t0;
        stack[sp++] = {node.first + (swap ? 0u : 1u), swap ? t0 : t1};
        current = node.first + (swap ? 1u : 0u);
        continue;
      }
      if (h0 || h1) { current = node.first + (h0 ? 0u : 1u); continue; }
    } else {
      ATRACER_COUNT(stats, tris_tested, node.count);
      for (std::uint32_t i = node.first; i < node.first + node.count; ++i) {
        const Triangle& t = tris_[i];
        float th, u, v;
        const bool h = Watertight ? intersect_triangle_watertight(sheared, ray.tmin, ray.tmax, t.p0, t.p1, t.p2, th, u, v)
                                   : intersect_triangle(ray.org, ray.dir, ray.tmin, ray.tmax, t.p0, t.p1, t.p2, th, u, v);
        if (h) {
          if constexpr (AnyHit) return true;
          ray.tmax = th;
          t_cull = th * kCullPad;
          *hit = {th, tree_.prim_ids[i], u, v};
          found = true;
        }
      }
    }
    // Pop the next node that can still hold a closer hit.
    for (;;) {
      if (sp == 0) return found;
      const Entry e = stack[--sp];
      if (e.t_near <= t_cull) { current = e.node; break; }
    }
  }
}

MemoryStats Bvh::memory() const {
  return {tree_.nodes.size() * sizeof(BvhNode), tree_.prim_ids.size() * sizeof(std::uint32_t),
          tris_.size() * sizeof(Triangle)};
}

std::string Bvh::describe() const {
  char buf[256];
  std::snprintf(buf, sizeof buf, "bvh: binary, %zu-byte nodes, %zu nodes (%zu leaves), depth %u, SAH cost %.2f",
                sizeof(BvhNode), tree_.nodes.size(), tree_.leaves, tree_.depth, atracer::sah_cost(tree_, config_));
  return buf;
}

}  // namespace atracer
