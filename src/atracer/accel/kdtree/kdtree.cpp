#include "atracer/accel/kdtree/kdtree.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "atracer/accel/common/interval.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/accel/common/tree_check.h"
#include "atracer/accel/common/parallel_build.h"
#include "atracer/util/error.h"

namespace atracer {

void KdTree::build(const SceneView& scene, const BuildConfig& config) {
  take_config(config);
  config.validate();
  config_ = config;
  const std::size_t n = scene.triangle_count();
  nodes_.clear();
  tris_.clear(config.watertight, indexed_leaves(config));
  leaves_ = references_ = 0;
  depth_ = 0;
  box_ = BBox{};
  if (n == 0) return;
  const unsigned threads = threads_;
  std::vector<PrimRef>& refs = scratch_.prims;
  make_prim_refs(scene, threads, refs, scratch_.copy_for(scene));
  box_ = reduce_build_chunks(
      0, static_cast<std::uint32_t>(n), threads, BBox{},
      [&](std::uint32_t b, std::uint32_t e) {
        BBox box;
        for (std::uint32_t i = b; i < e; ++i) box.extend(refs[i].bounds);
        return box;
      },
      [](BBox& acc, const BBox& b) { acc.extend(b); });
  const unsigned max_depth =
      std::min(kMaxDepth, static_cast<unsigned>(8.0 + 1.3 * std::log2(static_cast<double>(n))));
  KdBuildTree& tree = tree_scratch_;
  build_kdtree(refs, box_, config, max_depth, threads, tree);
  depth_ = tree.depth;
  ATRACER_CHECK(tree.nodes.size() < (1u << 30), "kd-tree too large for its node encoding");

  // The encoding: 8-byte nodes in the tree's order, each leaf's packs in node order.
  std::size_t leaves = 0;
  for (const KdBuildNode& k : tree.nodes) leaves += k.is_leaf() ? 1 : 0;
  tris_.reserve(tree.ids.size(), leaves);
  nodes_.resize(tree.nodes.size());
  for (std::size_t i = 0; i < tree.nodes.size(); ++i) {
    const KdBuildNode& k = tree.nodes[i];
    if (!k.is_leaf()) {
      nodes_[i] = {(k.index << 2) | k.axis, k.plane};
      continue;
    }
    const std::uint32_t first = tris_.add_leaf_later(tree.ids.data() + k.index, k.count);
    nodes_[i] = {(first << 2) | KdNode::kLeaf, std::bit_cast<float>(PackedTriangles<kPackWidth>::packs_for(k.count))};
    ++leaves_;
    references_ += k.count;
  }
  tris_.fill_later(scene, threads, scratch_.copy());
}

void KdTree::save(BlobWriter& out) const {
  save_tree(out, true);
  out.pod<std::uint64_t>(references_);
}

void KdTree::load(BlobReader& in, const BuildConfig& config, const SceneView& view) {
  const auto triangles = static_cast<std::uint32_t>(view.triangle_count());
  load_tree(in, config, view, true, "the kd-tree nodes");
  config_ = config;
  references_ = in.pod<std::uint64_t>("the reference count");
  if (triangles && nodes_.empty()) throw in.corrupt("a kd-tree over triangles has no nodes");
  // A triangle may sit in several leaves: the ids are checked against the
  // triangle count (PackedTriangles::load) and the reference count, not as a permutation.
  LeafCheck<kPackWidth> leaves(in, tris_, triangles, /*each_once=*/false);
  depth_ = check_tree(in, nodes_.size(), kMaxDepth, [&](std::uint32_t k, auto&& child) {
    const KdNode& node = nodes_[k];
    if (node.is_leaf()) {
      leaves.leaf(node.index(), node.packs());
    } else {
      child(std::uint64_t{k} + 1);  // below: the next node
      child(node.index());          // above
    }
  });
  leaves.finish(leaves_, true);
  check_count(in, "the reference count", references_, leaves.references(), "references");
}

template <bool AnyHit, bool Watertight>
bool KdTree::traverse(TraceRay<AnyHit>& ray, Hit* hit, TraversalStats* stats) const {
  return traverse_intervals<AnyHit, Watertight, kMaxDepth + 8>(
      nodes_.empty(), box_, tris_, ray, hit, stats,
      [this](const RayPrecomp& rp, IntervalEntry& cur, IntervalEntry* stack, unsigned& sp) {
        const KdNode& node = nodes_[cur.ref];
        if (node.is_leaf()) return IntervalStep::leaf(node.index(), node.packs());
        const int a = static_cast<int>(node.axis());
        const float s = node.value;
        const std::uint32_t below = cur.ref + 1, above = node.index();
        if constexpr (!Watertight) {
          // One split distance; the side of the origin is the near child. (The
          // two-plane step below, used here too, cost the default mode 14%.)
          const float o = rp.org[a];
          if (o == s) {  // on the plane: either side may hold the next hit
            stack[sp++] = {above, 0, cur.tn, cur.tf};
            cur.ref = below;
            return IntervalStep::descend();
          }
          const std::uint32_t near_child = o < s ? below : above, far_child = o < s ? above : below;
          const float ts = (s - o) * rp.inv_dir[a];
          cur.ref = near_child;
          if (!(ts > 0)) return IntervalStep::descend();  // moving away (or parallel): near side only
          return descend_split(near_child, far_child, std::min(pad_up(ts), cur.tf), std::max(pad_down(ts), cur.tn), cur, stack, sp);
        } else {
          // The plane is the near child's exit and the far child's entry (near:
          // below when moving up the axis). A ray behind the plane gets a
          // negative exit: the near child is skipped.
          return rp.sign[a] ? descend_two(rp, a, s, s, above, below, cur, stack, sp) : descend_two(rp, a, s, s, below, above, cur, stack, sp);
        }
      });
}
ATRACER_TRAVERSAL_INSTANCES(KdTree);

std::string KdTree::describe() const {
  char buf[256];
  std::snprintf(buf, sizeof buf, "kdtree (SAH kd-tree): %zu-byte nodes, %zu nodes (%zu leaves), depth %u, %zu references, %zu packs of %d",
                sizeof(KdNode), nodes_.size(), leaves_, depth_, references_, tris_.pack_count(), kPackWidth);
  return buf;
}

}  // namespace atracer
