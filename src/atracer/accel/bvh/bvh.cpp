#include "atracer/accel/bvh/bvh.h"

#include <cstdio>

#include "atracer/accel/bvh/spatial_sah.h"
#include "atracer/core/box_test.h"
#include "atracer/accel/common/box_traversal.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/accel/common/tree_check.h"
#include "atracer/simd/simd.h"
#include "atracer/util/error.h"
#include "atracer/util/aligned.h"

namespace atracer {

void Bvh::build(const SceneView& scene, const BuildConfig& config) {
  sweep_order_.clear();  // the leaf order changes (cleared first: a build may throw)
  sweep_leaves_.clear();  // (an empty scene's refit would not remake it)
  take_config(config);
  config_ = config;
  quality_ = BuildQuality::medium;  // until the build is done (a failed one may throw)
  triangles_ = 0;
  const std::size_t n = scene.triangle_count();
  if (config.quality == BuildQuality::high) {
    copy_triangles(scene, config.threads, scratch_);
    build_spatial_sah(scratch_.triangles, config, tree_);
  } else {
    make_build_refs(scene, config.threads, scratch_);
    build_binned_sah(n, config, tree_, scratch_);
  }
  reserve_huge(tris_, tree_.prim_ids.size());
  tris_.resize(tree_.prim_ids.size());  // more than n where spatial splits put a triangle in two leaves
  load_triangles(scene);
  triangles_ = n;
  quality_ = config.quality == BuildQuality::high ? BuildQuality::high : BuildQuality::medium;
  sah_cost_ = atracer::sah_cost(tree_, config);
}

void Bvh::load_triangles(const SceneView& scene) {
  const std::size_t n = tris_.size();
  // A build: in parallel chunks of leaf order, prefetching the triangles
  // ahead (the gather, not the arithmetic, limits it).
  const std::uint32_t* ids = tree_.prim_ids.data();
  parallel_chunks(n, threads_, [&](std::size_t begin, std::size_t end) {
    constexpr std::size_t kIndexAhead = 64, kVertexAhead = 32;  // triangles
    for (std::size_t i = begin; i < end; ++i) {
      if (i + kIndexAhead < end) prefetch_indices(scene, ids[i + kIndexAhead]);
      if (i + kVertexAhead < end) prefetch_vertices(scene, ids[i + kVertexAhead]);
      tris_[i] = scene.triangle(ids[i]);
    }
  }, 4096);
}

static_assert(sizeof(Vec3) == 3 * sizeof(float) && sizeof(Triangle) == 3 * sizeof(Vec3), "packed floats");

void Bvh::refit(const SceneView& scene) {
  ATRACER_CHECK(scene.triangle_count() == triangles_, "refit needs the topology of the last build");
  // One pass: the reverse sweep (children follow their parents, so it is a
  // post-order) loads each leaf's triangles as it boxes them. SlotCorners
  // holds their vertex indices in the order this sweep takes them (leaves
  // last to first), so the cache is read in order and the vertices of the
  // triangles kAhead further on are prefetched exactly, whatever the leaf
  // layout. (A gather pass and then the sweep took 1.2-1.5x as long; the
  // id-order scatter before it lost 15-25% on kitchen and sponza.)
  if (sweep_order_.size() != tris_.size()) {
    sweep_order_.clear();
    sweep_leaves_.clear();
    for (std::size_t k = tree_.nodes.size(); k-- > 0;)
      if (const BvhNode& node = tree_.nodes[k]; node.is_leaf()) {
        sweep_leaves_.push_back({static_cast<std::uint32_t>(k), static_cast<std::uint32_t>(sweep_order_.size())});
        for (std::uint32_t i = node.first; i < node.first + node.count; ++i) sweep_order_.push_back(i);
      }
    corners_.invalidate();
  }
  corners_.update(scene, sweep_order_.size(), [this](std::size_t c) { return tree_.prim_ids[sweep_order_[c]]; });
  const Vec3* pos = scene.positions.data();
  const std::uint32_t* corners = corners_.data();
  const std::size_t n = sweep_order_.size();
  Triangle* tris = tris_.data();
  constexpr std::size_t kAhead = 32;  // triangles
  // Leaf `node`'s triangles from cache entries [next, ...), up to entry `end`
  // for the prefetches: stores them and returns their conservative box.
  // Each corner is one 4-lane vector (x, y, z, 0), so a triangle's copy is
  // three stores and its conservative_bounds() (the same operations, lane by
  // lane) a handful of vector ops, where the scalar form moved and bounded
  // each coordinate on its own.
  using F = simd::vfloat<4>;
  const F pad_rel = F::broadcast(kBoundsPadRelative), pad_abs = F::broadcast(kBoundsPadAbsolute);
  // Vec3s and Triangles are packed floats (the static_assert above), read and written as such.
  const auto* in = reinterpret_cast<const float*>(pos);
  auto load_leaf = [&](const BvhNode& node, std::size_t next, std::size_t end) {
    F lo = F::broadcast(kInfinity), hi = F::broadcast(-kInfinity);
    for (std::uint32_t i = node.first; i < node.first + node.count; ++i, ++next) {
      if (next + kAhead < end)
        for (std::size_t c = 0; c < 3; ++c) __builtin_prefetch(pos + corners[(next + kAhead) * 3 + c]);
      const std::uint32_t* v = corners + next * 3;
      auto* out = reinterpret_cast<float*>(&tris[i]);
      const F p0 = simd::load_xyz(in + 3 * std::size_t{v[0]}), p1 = simd::load_xyz(in + 3 * std::size_t{v[1]}),
              p2 = simd::load_xyz(in + 3 * std::size_t{v[2]});
      simd::store_xyz(out, p0);
      simd::store_xyz(out + 3, p1);
      simd::store_xyz(out + 6, p2);
      const F t_lo = simd::min(simd::min(p0, p1), p2), t_hi = simd::max(simd::max(p0, p1), p2);
      const F pad = pad_rel * simd::max(simd::abs(t_lo), simd::abs(t_hi)) + pad_abs;
      lo = simd::min(lo, t_lo - pad);
      hi = simd::max(hi, t_hi + pad);
    }
    return BBox{{lo[0], lo[1], lo[2]}, {hi[0], hi[1], hi[2]}};
  };
  // On more threads, for a tree large enough: the leaves first, in parallel
  // chunks of the sweep's leaf order, then the sweep over the inner nodes
  // alone. Boxes are unions (exact in any order) and the SAH sum keeps the
  // sweep's order, so the tree and its cost are the same on any thread count.
  constexpr std::size_t kLeavesPerChunk = 512;
  const bool split = threads_ > 1 && sweep_leaves_.size() > kLeavesPerChunk;
  if (split) {
    parallel_chunks(sweep_leaves_.size(), threads_, [&](std::size_t begin, std::size_t end) {
      const std::size_t last = end < sweep_leaves_.size() ? sweep_leaves_[end].first_entry : n;
      for (std::size_t l = begin; l < end; ++l) {
        BvhNode& node = tree_.nodes[sweep_leaves_[l].node];
        node.bounds = load_leaf(node, sweep_leaves_[l].first_entry, last);
      }
    }, kLeavesPerChunk);
  }
  SahSum sah{cost_traversal_, cost_intersect_};
  std::size_t next = 0;  // the next cache entry
  for (std::size_t k = tree_.nodes.size(); k-- > 0;) {
    BvhNode& node = tree_.nodes[k];
    if (node.is_leaf()) {
      if (!split) {
        node.bounds = load_leaf(node, next, n);
        next += node.count;
      }
      sah.leaf(node.bounds, node.count);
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
  sweep_order_.clear();  // before anything can throw: the tree is about to change
  sweep_leaves_.clear();
  take_config(config);
  config_ = config;
  in.array(tree_.nodes, "the BVH nodes");
  in.array(tree_.prim_ids, "the triangle order");
  tree_.leaves = in.pod<std::uint64_t>("the leaf count");
  triangles_ = 0;
  quality_ = BuildQuality::medium;
  if (config.quality == BuildQuality::high) {
    check_covers(in, tree_.prim_ids, triangles, spatial_reference_limit(triangles));  // spatial splits: a triangle in two leaves
  } else {
    if (tree_.prim_ids.size() != triangles)
      throw in.corrupt("the BVH orders " + std::to_string(tree_.prim_ids.size()) + " triangles of " + std::to_string(triangles));
    check_permutation(in, tree_.prim_ids, triangles);  // each triangle once: the order a build writes
  }
  const std::size_t refs = tree_.prim_ids.size();
  tris_.resize(refs);
  for (std::size_t i = 0; i < refs; ++i) tris_[i] = view.triangle(tree_.prim_ids[i]);
  if (triangles && tree_.nodes.empty()) throw in.corrupt("a BVH over triangles has no nodes");
  // The leaves split the order into disjoint ranges that cover it (a triangle
  // in no leaf would never be hit).
  std::vector<char> covered(refs, 0);
  std::uint64_t leaves = 0;
  tree_.depth = check_tree(in, tree_.nodes.size(), kBinaryStackSize, [&](std::uint32_t k, auto&& child) {
    const BvhNode& node = tree_.nodes[k];
    if (node.is_leaf()) {
      if (node.first > refs || node.count > refs - node.first) throw in.corrupt("a leaf's triangles are out of range");
      ++leaves;
      for (std::uint32_t i = node.first; i < node.first + node.count; ++i) {
        if (covered[i]) throw in.corrupt("triangle " + std::to_string(i) + " of the order is in two leaves");
        covered[i] = 1;
      }
    } else {
      child(node.first);
      child(std::uint64_t{node.first} + 1);
    }
  });
  for (std::size_t i = 0; i < refs; ++i)
    if (!covered[i]) throw in.corrupt("triangle " + std::to_string(i) + " of the order is in no leaf");
  check_count(in, "the leaf count", tree_.leaves, leaves, "leaves");
  triangles_ = triangles;
  quality_ = config.quality == BuildQuality::high ? BuildQuality::high : BuildQuality::medium;
}

template <bool AnyHit, bool Watertight>
bool Bvh::traverse(TraceRay<AnyHit>& ray, Hit* hit, TraversalStats* stats) const {
  ATRACER_COUNT(stats, rays, 1);
  if (tree_.nodes.empty()) return false;
  const BvhNode* nodes = tree_.nodes.data();
  const RayPrecomp rp = box_ray<Watertight>(ray, nodes[0].bounds);
  const ShearedRay sheared = Watertight ? ShearedRay(ray) : ShearedRay();
  float t_root;
  float t_cull = ray.tmax * kCullPad;  // see kCullPad
  if (!intersect_box(nodes[0].bounds, rp, ray.tmin, t_cull, t_root)) return false;
  bool found = false;
  // The traverser of box_traversal.h with the two children's scalar box
  // tests, nearest first for both queries, and the scalar triangle test.
  struct Entry { std::uint32_t node; float t_near; };
  return traverse_boxes<AnyHit, kBinaryStackSize>(
      Entry{0, t_root}, t_cull, found,
      [&](const Entry& e) ATRACER_INLINE_LAMBDA { return nodes[e.node].is_leaf(); },
      [&](const Entry& e) ATRACER_INLINE_LAMBDA {
        const BvhNode& node = nodes[e.node];
        ATRACER_COUNT(stats, tris_tested, node.count);
        for (std::uint32_t i = node.first; i < node.first + node.count; ++i) {
          const Triangle& t = tris_[i];
          float th, u, v;
          const bool h = Watertight ? intersect_triangle_watertight(sheared, ray.tmin, ray.tmax, t.p0, t.p1, t.p2, th, u, v)
                                     : intersect_triangle(ray.org, ray.dir, ray.tmin, ray.tmax, t.p0, t.p1, t.p2, th, u, v);
          if (h) {
            if constexpr (AnyHit) {
              return true;
            } else {
              ray.tmax = th;
              t_cull = th * kCullPad;
              *hit = {th, tree_.prim_ids[i], u, v};
              found = true;
            }
          }
        }
        return false;
      },
      [&](Entry& e, Entry* stk, unsigned& sp) ATRACER_INLINE_LAMBDA {
        const std::uint32_t first = nodes[e.node].first;
        float t[2];
        const unsigned hits = (intersect_box(nodes[first].bounds, rp, ray.tmin, t_cull, t[0]) ? 1u : 0u) |
                              (intersect_box(nodes[first + 1].bounds, rp, ray.tmin, t_cull, t[1]) ? 2u : 0u);
        if (!hits) return false;
        e = nearest_first(hits, [&](int c) ATRACER_INLINE_LAMBDA { return Entry{first + static_cast<std::uint32_t>(c), t[c]}; },
                          stk, sp);
        return true;
      },
      stats);
}

MemoryStats Bvh::memory() const {
  return {tree_.nodes.size() * sizeof(BvhNode), tree_.prim_ids.size() * sizeof(std::uint32_t),
          tris_.size() * sizeof(Triangle)};
}

std::string Bvh::describe() const {
  char buf[256];
  std::snprintf(buf, sizeof buf, "bvh: binary, %zu-byte nodes, %zu nodes (%zu leaves), depth %u, SAH cost %.2f%s",
                sizeof(BvhNode), tree_.nodes.size(), tree_.leaves, tree_.depth, atracer::sah_cost(tree_, config_),
                quality_ == BuildQuality::high ? ", spatial splits" : "");
  return buf;
}

}  // namespace atracer
