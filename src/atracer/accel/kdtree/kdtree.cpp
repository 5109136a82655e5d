#include "atracer/accel/kdtree/kdtree.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "atracer/accel/common/interval.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/accel/common/tree_check.h"
#include "atracer/accel/common/parallel_build.h"
#include "atracer/util/blob.h"
#include "atracer/util/error.h"
#include "atracer/util/aligned.h"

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
  reserve_huge(nodes_, tree.nodes.size());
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
  load_tree(in, config, view, true, "the kd-tree nodes");
  config_ = config;
  references_ = in.pod<std::uint64_t>("the reference count");
  // A triangle may sit in several leaves: the ids are checked against the
  // triangle count (PackedTriangles::load) and the reference count, not as a permutation.
  const LoadedTree tree = check_loaded_tree(in, view.triangle_count(), "a kd-tree", kMaxDepth, TriangleRefs::any, true,
                                            [&](std::uint32_t k, auto& leaves, auto&& child) {
                                              const KdNode& node = nodes_[k];
                                              if (node.is_leaf()) {
                                                leaves.leaf(node.index(), node.packs());
                                              } else {
                                                child(std::uint64_t{k} + 1);  // below: the next node
                                                child(node.index());          // above
                                              }
                                            });
  depth_ = tree.depth;
  check_count(in, "the reference count", references_, tree.references, "references");
  check_conservative(in, view);
}

// A kd-tree cannot be refitted after loading (as the other structures are,
// serialize.cpp), so its load checks what traversal relies on: the scene box
// is the union of the triangles' conservative bounds (as a build computes
// it), every split plane is finite and inside its node's cell, and every
// triangle is in every leaf that the builder's own rule would send it to.
// That rule (kdtree_builder.cpp, split_kd) clips a triangle's conservative
// box to each cell and sends it below a plane when the clipped box starts
// below it (or lies in it), above when it ends above it; the clipping is a
// box intersection, so descending the box from the root with the same
// comparisons reaches exactly the leaves a build would put it in, and a
// genuine file always passes. A triangle in more leaves than that is
// harmless (one more test); one missing from a leaf it overlaps, a shifted,
// scaled or non-finite plane (which moves or empties cells) or a shrunk
// scene box is refused. Cost: a sort of each leaf's ids and one descent per
// triangle, about the references times the depth.
void KdTree::check_conservative(const BlobReader& in, const SceneView& view) const {
  const std::size_t n = view.triangle_count();
  if (nodes_.empty()) return;
  BBox box;
  for (std::size_t t = 0; t < n; ++t) box.extend(conservative_bounds(view.triangle(t)));
  for (int a = 0; a < 3; ++a)
    if (!(box_.lo[a] == box.lo[a] && box_.hi[a] == box.hi[a]))
      throw in.corrupt("the kd-tree's scene box is not its triangles' bounds");
  // Each leaf's ids, sorted, and how many leaves each triangle is in.
  std::vector<std::size_t> first(nodes_.size() + 1, 0);
  std::vector<std::uint32_t> ids;
  ids.reserve(references_);
  std::vector<std::uint32_t> leaves_of(n, 0);
  for (std::size_t k = 0; k < nodes_.size(); ++k) {
    first[k] = ids.size();
    const KdNode& node = nodes_[k];
    if (!node.is_leaf()) continue;
    for (std::uint32_t p = node.index(); p < node.index() + node.packs(); ++p)
      for (int l = 0; l < kPackWidth; ++l)
        if (const std::uint32_t id = tris_.id(p, l); id != kInvalidId) ids.push_back(id);
    std::sort(ids.begin() + static_cast<std::ptrdiff_t>(first[k]), ids.end());
    const auto last = std::unique(ids.begin() + static_cast<std::ptrdiff_t>(first[k]), ids.end());
    ids.erase(last, ids.end());
    for (std::size_t i = first[k]; i < ids.size(); ++i) ++leaves_of[ids[i]];
  }
  first[nodes_.size()] = ids.size();
  for (std::size_t t = 0; t < n; ++t)
    if (leaves_of[t] == 0) throw in.corrupt("triangle " + std::to_string(t) + " is in no leaf of the kd-tree");
  // The cells, parents before children (check_tree: children follow their parents).
  std::vector<BBox> cell(nodes_.size());
  cell[0] = box_;
  for (std::size_t k = 0; k < nodes_.size(); ++k) {
    const KdNode& node = nodes_[k];
    if (node.is_leaf()) continue;
    const int a = static_cast<int>(node.axis());
    const float s = node.value;
    if (!std::isfinite(s) || s < cell[k].lo[a] || s > cell[k].hi[a])
      throw in.corrupt("node " + std::to_string(k) + "'s split plane " + std::to_string(s) + " on axis " + std::to_string(a) +
                       " is outside its cell [" + std::to_string(cell[k].lo[a]) + ", " + std::to_string(cell[k].hi[a]) + "]");
    cell[k + 1] = cell[k];
    cell[k + 1].hi[a] = s;
    cell[node.index()] = cell[k];
    cell[node.index()].lo[a] = s;
  }
  // Each triangle's box down the tree, clipped to each cell as the builder
  // clips it (the clipped box on the split's axis is the box's extent there
  // intersected with the cell's): the below child in the loop, the above one
  // on a stack when the box straddles the plane.
  std::vector<std::uint32_t> stack;
  for (std::size_t t = 0; t < n; ++t) {
    const BBox b = conservative_bounds(view.triangle(t));
    std::uint32_t k = 0;
    for (;;) {
      const KdNode& node = nodes_[k];
      if (node.is_leaf()) {
        const auto leaf = ids.begin() + static_cast<std::ptrdiff_t>(first[k]);
        if (!std::binary_search(leaf, ids.begin() + static_cast<std::ptrdiff_t>(first[k + 1]), static_cast<std::uint32_t>(t)))
          throw in.corrupt("triangle " + std::to_string(t) + " overlaps leaf " + std::to_string(k) + "'s cell but is not in it");
        if (stack.empty()) break;
        k = stack.back();
        stack.pop_back();
        continue;
      }
      const int a = static_cast<int>(node.axis());
      const float s = node.value;
      const float lo = std::max(b.lo[a], cell[k].lo[a]), hi = std::min(b.hi[a], cell[k].hi[a]);
      const bool below = lo < s || (lo == s && hi == s), above = hi > s;
      if (below && above) stack.push_back(node.index());
      k = below ? k + 1 : node.index();
    }
  }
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
