#pragma once
/// \file Pieces shared by the wide BVHs whose nodes keep their children's
/// boxes in SoA slots (sbvh's QbvhNode, bvh8's Bvh8Node): a Node has
/// `float bounds[6][W]` (bounds[2a][c] / bounds[2a+1][c]: slot c's min / max
/// on axis a), `std::uint32_t child[W]` (an inner node's index, kLeafBit |
/// first pack, or kEmptySlot, whose box is the empty one), and
/// `std::uint16_t packs[W]` (a leaf slot's packs). Children follow their
/// parents in the array.
#include <cstdint>
#include <iterator>
#include <string>
#include <type_traits>

#include "atracer/accel/bvh/binned_sah.h"
#include "atracer/accel/bvh/spatial_sah.h"
#include "atracer/accel/common/packed_tree.h"
#include "atracer/accel/common/packed_triangles.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/accel/common/tree_check.h"
#include "atracer/core/bbox.h"
#include "atracer/util/aligned.h"
#include "atracer/util/blob.h"

namespace atracer {

/// A stack entry of the slot trees' single-ray traversals: a child reference
/// (a node, or kLeafBit | first pack) with a leaf's pack count, and for
/// closest hit the entry distance that the pop culls against. Any hit's
/// entries carry no distance: its t_cull never shrinks (the first hit ends
/// the query), so an entry pushed in front of it stays there and the pop
/// needs no test (Embree's occlusion stack holds node references only).
struct SlotNearEntry {
  std::uint32_t ref;
  std::uint32_t packs;
  float t_near;
};
struct SlotAnyEntry {
  std::uint32_t ref;
  std::uint32_t packs;
};
template <bool AnyHit>
using SlotStackEntry = std::conditional_t<AnyHit, SlotAnyEntry, SlotNearEntry>;
/// The entry of `ref`; any hit drops t_near.
template <bool AnyHit>
inline SlotStackEntry<AnyHit> slot_entry(std::uint32_t ref, std::uint32_t packs, [[maybe_unused]] float t_near) {
  if constexpr (AnyHit) return {ref, packs};
  else return {ref, packs, t_near};
}

template <class Node>
inline constexpr int kSlots = static_cast<int>(std::size(Node{}.child));

template <class Node>
void set_slot_box(Node& n, int c, const BBox& b) {
  for (int a = 0; a < 3; ++a) {
    n.bounds[2 * a][c] = b.lo[a];
    n.bounds[2 * a + 1][c] = b.hi[a];
  }
}

/// Slot c's box, as set_slot_box wrote it.
template <class Node>
BBox slot_box(const Node& n, int c) {
  return {{n.bounds[0][c], n.bounds[2][c], n.bounds[4][c]}, {n.bounds[1][c], n.bounds[3][c], n.bounds[5][c]}};
}

/// The union of a node's slot boxes: each row's least or greatest lane (an
/// empty slot's box, +inf / -inf, changes no union), exactly the scalar
/// union. Against the slot-by-slot loop (`structures_bench --res 2 --reps 31
/// --threads 1`, three alternating rounds, median refit ms): sbvh kitchen
/// 0.69 -> 0.65, bvh8 kitchen 0.61 -> 0.58, exploding-dragon 0.58 -> 0.56.
template <class Node>
BBox node_box(const Node& n) {
  constexpr int W = kSlots<Node>;
  using F = simd::vfloat<W>;
  BBox b;
  for (int a = 0; a < 3; ++a) {
    b.lo[a] = simd::reduce_min(F::load(n.bounds[2 * a]));
    b.hi[a] = simd::reduce_max(F::load(n.bounds[2 * a + 1]));
  }
  return b;
}

/// Refit's sweep: rewrites every slot box from the leaves' pack bounds up (a
/// reverse sweep visits children first) and sums the SAH cost; returns the
/// root's box.
template <class Node, int W>
BBox sweep_slot_nodes(AlignedVector<Node>& nodes, const PackedTriangles<W>& tris, SahSum& sah) {
  for (std::size_t k = nodes.size(); k-- > 0;) {
    Node& q = nodes[k];
    for (int c = 0; c < kSlots<Node>; ++c) {
      const std::uint32_t ch = q.child[c];
      if (ch == Node::kEmptySlot) continue;
      if (ch & Node::kLeafBit) {
        const BBox b = tris.leaf_bounds(ch & ~Node::kLeafBit, q.packs[c]);
        set_slot_box(q, c, b);
        sah.leaf(b, q.packs[c] * static_cast<std::uint32_t>(W));
      } else {
        set_slot_box(q, c, node_box(nodes[ch]));
      }
    }
    sah.inner(node_box(q));
  }
  return nodes.empty() ? BBox{} : node_box(nodes[0]);
}

/// The SAH cost sum of sweep_slot_nodes() over the slot boxes as they are,
/// in the sweep's order (so the same sum, bit for bit, when they are the
/// boxes the sweep would write); returns the root's box. A build whose slot
/// boxes are already the leaves' pack bounds calls this instead of the sweep.
template <class Node, int W>
BBox sum_slot_sah(const AlignedVector<Node>& nodes, SahSum& sah) {
  for (std::size_t k = nodes.size(); k-- > 0;) {
    const Node& q = nodes[k];
    for (int c = 0; c < kSlots<Node>; ++c) {
      const std::uint32_t ch = q.child[c];
      if (ch == Node::kEmptySlot || !(ch & Node::kLeafBit)) continue;
      sah.leaf(slot_box(q, c), q.packs[c] * static_cast<std::uint32_t>(W));
    }
    sah.inner(node_box(q));
  }
  return nodes.empty() ? BBox{} : node_box(nodes[0]);
}

/// Checks a loaded node's slots: an empty slot has the empty box (traversal
/// tells it by that box, which no ray enters) and no packs, each leaf goes to
/// `leaves` (which checks its packs), and each inner child to `child`
/// (check_tree's callback).
template <class Node, int W, class Child>
void check_slots(const BlobReader& in, const Node& q, LeafCheck<W>& leaves, const char* what, Child&& child) {
  for (int c = 0; c < kSlots<Node>; ++c) {
    if (q.child[c] == Node::kEmptySlot) {
      for (int a = 0; a < 3; ++a)
        if (!(q.bounds[2 * a][c] == kInfinity && q.bounds[2 * a + 1][c] == -kInfinity))
          throw in.corrupt(std::string("an empty ") + what + " slot has a box");
      // kEmptySlot has the leaf bit: a ray with NaN slab distances enters the
      // slot and tests its packs, so there must be none.
      if (q.packs[c] != 0) throw in.corrupt(std::string("an empty ") + what + " slot has packs");
    } else if (q.child[c] & Node::kLeafBit) {
      leaves.leaf(q.child[c] & ~Node::kLeafBit, q.packs[c]);
    } else {
      child(q.child[c]);
    }
  }
}

/// A PackedTree of slot nodes (sbvh, bvh8): the refit's sweep, the build's
/// SAH sum and the saved form, which are the same for every slot layout.
template <class Derived, class Node, int W>
class SlotTree : public PackedTree<Derived, Node, W> {
 public:
  void save(BlobWriter& out) const override { this->save_tree(out, false); }
  BuildQuality tree_quality() const override { return quality_; }

 protected:
  BuildQuality quality_ = BuildQuality::medium;  ///< The last build's (or load's): high, spatial splits.
  /// A build's binary tree over `scene` into `tree`: the split BVH where
  /// `config` asks for high quality (the triangles copied in id order for
  /// it and the pack fill), binned SAH otherwise (the triangles copied where
  /// copy_for says). quality_ is medium until the caller's build is done.
  void build_binary(const SceneView& scene, const BuildConfig& config, BuildScratch& scratch, BinaryTree& tree, LeafRule leaf,
                    AlignedVector<float>* areas = nullptr) {
    quality_ = BuildQuality::medium;
    if (config.quality == BuildQuality::high) {
      copy_triangles(scene, config.threads, scratch, areas);
      build_spatial_sah(scratch.triangles, config, tree, leaf);
    } else {
      make_build_refs(scene, config.threads, scratch, scratch.copy_for(scene), areas);
      build_binned_sah(scene.triangle_count(), config, tree, scratch, leaf);
    }
  }
  /// After a build: the quality its tree has.
  void built(const BuildConfig& config) { quality_ = config.quality == BuildQuality::high ? BuildQuality::high : BuildQuality::medium; }
  /// The load of every slot layout (`what`: "SBVH", "BVH8", and `a_what`,
  /// "an SBVH", in errors): the
  /// nodes and packs, then every node's slots checked (check_slots), and
  /// node_check(q) for what a layout adds (sbvh: its axes); each triangle in
  /// exactly one leaf, the tree no deeper than the traversal stack.
  template <class NodeCheck>
  void load_slots(BlobReader& in, const BuildConfig& config, const SceneView& view, const char* what, const char* a_what,
                  NodeCheck&& node_check) {
    this->load_tree(in, config, view, false, (std::string("the ") + what + " nodes").c_str(), /*index_leaves=*/false);
    // A tree with spatial splits (--quality high) holds some triangles in two leaves.
    quality_ = BuildQuality::medium;
    const TriangleRefs refs = config.quality == BuildQuality::high ? TriangleRefs::at_least_once : TriangleRefs::once;
    this->depth_ = this->check_loaded_tree(in, view.triangle_count(), a_what, kBinaryStackSize, refs, true,
                                           [&](std::uint32_t k, auto& leaves, auto&& child) {
                                             const Node& q = this->nodes_[k];
                                             node_check(q);
                                             check_slots(in, q, leaves, what, child);
                                           })
                       .depth;
    this->box_ = this->nodes_.empty() ? BBox{} : node_box(this->nodes_[0]);
    built(config);
  }
  /// Refit's sweep: every slot box from the leaves' pack bounds up, box_ and sah_cost_.
  void sweep() {
    SahSum sah{this->cost_traversal_, this->cost_intersect_};
    this->box_ = sweep_slot_nodes(this->nodes_, this->tris_, sah);
    this->sah_cost_ = sah.cost(this->box_);
  }
  /// box_ and sah_cost_ from the slot boxes a build wrote (sum_slot_sah): each
  /// leaf's is its binary leaf's, the union of the same conservative bounds
  /// the packs get, so the sum is the one sweep() gives the same positions.
  void sum_cost() {
    SahSum sah{this->cost_traversal_, this->cost_intersect_};
    this->box_ = sum_slot_sah<Node, W>(this->nodes_, sah);
    this->sah_cost_ = sah.cost(this->box_);
  }
};

}  // namespace atracer
