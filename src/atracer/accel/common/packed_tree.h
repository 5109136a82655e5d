#pragma once
/// \file PackedTree: what the structures whose nodes sit in one array above
/// PackedTriangles leaves share (bih, kdtree, sbih, sbih2, and through
/// SlotTree in slot_nodes.h sbvh and bvh8): the arrays and
/// their accessors, memory and node counts, saving, and refit (the packs
/// take the new positions, then Derived::sweep() redoes the nodes).
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "atracer/accel/common/packed_triangles.h"
#include "atracer/accel/common/tree_check.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/util/aligned.h"
#include "atracer/util/blob.h"
#include "atracer/util/error.h"

namespace atracer {

/// The first half of such a refit: the packs take the scene's new positions;
/// returns whether there are nodes to sweep (an empty scene builds none, and
/// its refit, like bvh's and brute's, has nothing to do).
template <int W>
inline bool refit_leaves(PackedTriangles<W>& tris, bool no_nodes, const SceneView& scene, unsigned threads) {
  if (no_nodes) {
    ATRACER_CHECK(scene.triangle_count() == 0, "refit needs the topology of the last build (refit before build?)");
    return false;
  }
  tris.refit(scene, threads);
  return true;
}

/// Whether a structure on PackedTree keeps ids only (LeafLayout::index).
inline bool indexed_leaves(const BuildConfig& config) { return config.leaf_layout == LeafLayout::index; }

/// Derived provides traverse<AnyHit, Watertight> (see TraversalAccel) and,
/// with Sweeps, `void sweep()` (naming this class a friend); without, its own
/// refit (the kd-tree rebuilds).
template <class Derived, class Node, int W = 4, bool Sweeps = true>
class PackedTree : public TraversalAccel<Derived> {
 public:
  static constexpr int kPackWidth = W;
  void refit(const SceneView& scene) override {
    if constexpr (Sweeps) {
      if (refit_leaves(tris_, nodes_.empty(), scene, this->threads_)) static_cast<Derived*>(this)->sweep();
    } else {
      throw Error(this->name() + ": refit has no node sweep");
    }
  }
  MemoryStats memory() const override { return {nodes_.size() * sizeof(Node), tris_.ref_bytes(), tris_.triangle_bytes()}; }
  std::size_t node_count() const override { return nodes_.size(); }
  bool supports_save() const override { return true; }
  LeafLayout leaf_layout() const override { return tris_.indexed() ? LeafLayout::index : LeafLayout::copy; }

  const AlignedVector<Node>& nodes() const { return nodes_; }
  const BBox& bounds() const { return box_; }
  const PackedTriangles<W>& triangles() const { return tris_; }

  /// This tree becomes a copy of `o`: its nodes, packs, box and the
  /// configuration they were built with (a motion-blur structure refits the
  /// copy to the shutter's other end: the same tree, its boxes at both ends).
  void copy_tree(const PackedTree& o) {
    nodes_ = o.nodes_;
    tris_ = o.tris_;
    box_ = o.box_;
    leaves_ = o.leaves_;
    depth_ = o.depth_;
    this->watertight_ = o.watertight_;
    this->threads_ = o.threads_;
    this->cost_traversal_ = o.cost_traversal_;
    this->cost_intersect_ = o.cost_intersect_;
    this->sah_cost_ = o.sah_cost_;
  }

 protected:
  /// What every save starts with: the nodes, the packs, the scene box where
  /// the format keeps it (`with_box`), the leaf count.
  void save_tree(BlobWriter& out, bool with_box) const {
    out.array(nodes_);
    tris_.save(out);
    if (with_box) out.pod(box_);
    out.pod<std::uint64_t>(leaves_);
  }
  /// load's counterpart, after take_config(config); `nodes_what` names the
  /// node array in errors ("the BIH nodes"). `index_leaves` false: the
  /// structure always keeps copies (sbvh, bvh8), so a file whose header
  /// claims index leaves is not one it wrote, and is refused.
  void load_tree(BlobReader& in, const BuildConfig& config, const SceneView& view, bool with_box, const char* nodes_what,
                 bool index_leaves = true) {
    if (indexed_leaves(config) && !index_leaves)
      throw in.corrupt("the header says the leaves hold triangle indices, which " + this->name() + " never keeps");
    this->take_config(config);
    in.array(nodes_, nodes_what);
    tris_.load(in, view, config.watertight, indexed_leaves(config));
    if (with_box) box_ = in.pod<BBox>("the scene box");
    leaves_ = in.pod<std::uint64_t>("the leaf count");
  }

  /// What every load checks after load_tree and what the format adds
  /// (`a_what`: "a BIH", in errors): a structure over triangles has nodes;
  /// visit(k, leaves, child) checks node k, names its leaves' packs to
  /// leaves.leaf(first, packs) (a LeafCheck: each triangle in as many
  /// leaves as `refs` says) and its children to
  /// child(index) (check_tree: every node reached once, no deeper than
  /// max_depth); then every pack in a leaf and the saved leaf count (the
  /// empty leaves counted where `empty_leaves_count`). Returns the node
  /// depth and the leaves' references.
  struct LoadedTree {
    unsigned depth = 0;
    std::uint64_t references = 0;
  };
  template <class Visit>
  LoadedTree check_loaded_tree(const BlobReader& in, std::size_t triangles, const char* a_what, unsigned max_depth,
                               TriangleRefs refs, bool empty_leaves_count, Visit&& visit) const {
    if (triangles && nodes_.empty()) throw in.corrupt(std::string(a_what) + " over triangles has no nodes");
    LeafCheck<W> leaves(in, tris_, triangles, refs);
    LoadedTree out;
    out.depth = check_tree(in, nodes_.size(), max_depth, [&](std::uint32_t k, auto&& child) { visit(k, leaves, child); });
    leaves.finish(leaves_, empty_leaves_count);
    out.references = leaves.references();
    return out;
  }

  AlignedVector<Node> nodes_;
  PackedTriangles<W> tris_;
  BBox box_;
  std::size_t leaves_ = 0;
  unsigned depth_ = 0;
  std::vector<BBox> node_boxes_;  ///< The interval structures' refit sweep's box per node (sweep_reverse; working memory).
};

}  // namespace atracer
