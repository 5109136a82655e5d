#pragma once
/// \file Collapse of the binary SAH tree into an M-wide tree, separate from
/// any node encoding (tinybvh's MBVH<M>::ConvertFrom, then e.g.
/// BVH8_CPU::ConvertFrom): a structure collapses once and then writes its own
/// node layout (SoA boxes, quantised boxes, ...) from the WideTree.
/// Each wide node starts from a binary inner node's two children and keeps
/// replacing the inner child of largest surface area by its own two children
/// until it has M children or only leaves (the "adopt the largest child
/// first" rule, instead of the SBVH's fixed grandchildren).
#include <algorithm>
#include <array>
#include <cstdint>
#include <limits>
#include <span>
#include <utility>
#include <vector>

#include "atracer/accel/bvh/binned_sah.h"
#include "atracer/util/aligned.h"
#include "atracer/util/error.h"
#include "atracer/util/force_inline.h"
#include "atracer/util/parallel.h"

namespace atracer {

/// An M-wide tree over the nodes of a BinaryTree. Node 0 is the root; a
/// child's index is greater than its parent's (a reverse sweep is a post-order).
template <int M>
struct WideTree {
  struct Child {
    std::uint32_t bin;    ///< The binary node this slot holds (its box, and its prims if a leaf).
    std::uint32_t wide;   ///< For an inner slot, the wide node below; kInvalidId for a leaf.
  };
  struct Node {
    std::array<Child, M> child;
    int count = 0;  ///< Slots in use: child[0, count).
  };
  AlignedVector<Node> nodes;
  unsigned depth = 0;  ///< Levels of wide nodes (a lone root is 1).
  /// collapse_wide's scratch: triangles below each binary node (unzeroed on
  /// growing: the sweep writes every node's before reading it).
  UninitVector<std::uint32_t> prims;
  UninitVector<float> area, key;  ///< Likewise: their summed area, and the slot order's key.
};

/// The order of a wide node's slots.
enum class SlotOrder {
  collapse,          ///< As the collapse leaves them.
  most_prims_first,  ///< By the triangles below each slot, most first (ties: collapse order).
  /// By n * A / a, largest first (ties: collapse order), for the n triangles
  /// below a slot, of summed area a, under its box of half area A: most
  /// triangles tested per area of occluder offered, most first. Needs each
  /// triangle's area (collapse_wide's `prim_area`).
  most_cover_last,
};

/// Subtrees the sweep of the triangles below each node (collapse_wide) hands
/// to threads: a fixed count, so that the work is split alike on any thread
/// count (the values depend on nothing but the tree anyway).
inline constexpr std::size_t kSweepSubtrees = 64;

/// collapse_wide's sweep: out.prims[i] for every binary node i, the
/// triangles below it, and with `cover` out.area[i] (their summed
/// `prim_area`) and out.key[i] (most_cover_last's n * A / a), each node's
/// from its children's, in the same operations whatever the order. The top
/// nodes breadth-first until kSweepSubtrees subtrees wait, the subtrees post-
/// order on `threads` threads, then the top from the bottom up. (On one
/// thread, or for a tree of at most 65,536 nodes, a plain reverse sweep.)
/// The serial sweep was 14-15 ms of a cold bvh8 build at 1.6M triangles
/// (the first faults of these arrays) and 6 ms of a rebuild. False where a
/// leaf holds a triangle `prim_area` lacks.
template <int M>
bool sweep_below(const BinaryTree& tree, WideTree<M>& out, bool cover, std::span<const float> prim_area, unsigned threads) {
  const std::size_t n = tree.nodes.size();
  out.prims.resize(n);
  if (cover) {
    out.area.resize(n);
    out.key.resize(n);
  }
  // (A spatial-split tree's leaves may hold a triangle twice: prim_ids can
  // be longer than the triangles.)
  if (cover && !std::all_of(tree.prim_ids.begin(), tree.prim_ids.end(), [&](std::uint32_t id) { return id < prim_area.size(); }))
    return false;
  std::uint32_t* const prims = out.prims.data();
  float* const area = out.area.data();
  float* const key = out.key.data();
  // Node i from its children's (done) or its leaf's triangles; inlined at
  // both calls (a call a node cost one thread 2 ms of 12 at 1.6M triangles).
  auto value = [&](std::size_t i) ATRACER_INLINE_LAMBDA {
    const BvhNode& b = tree.nodes[i];
    prims[i] = b.is_leaf() ? b.count : prims[b.first] + prims[b.first + 1];
    if (!cover) return;
    float a = 0.0f;
    if (b.is_leaf()) {
      for (std::uint32_t k = 0; k < b.count; ++k) a += prim_area[tree.prim_ids[b.first + k]];
    } else {
      a = area[b.first] + area[b.first + 1];
    }
    area[i] = a;
    // Degenerate triangles only (a = 0): tested last, whatever their box.
    key[i] = a > 0.0f ? static_cast<float>(prims[i]) * b.bounds.half_area() / a : std::numeric_limits<float>::infinity();
  };
  if (threads <= 1 || n <= 65536) {
    // One thread: the reverse sweep in index order (a child's index is
    // greater than its parent's).
    for (std::size_t i = n; i-- > 0;) value(i);
    return true;
  }
  std::vector<std::uint32_t> top, roots{0};
  while (roots.size() < kSweepSubtrees) {
    std::vector<std::uint32_t> next;
    for (const std::uint32_t r : roots) {
      const BvhNode& b = tree.nodes[r];
      if (b.is_leaf()) {
        next.push_back(r);
        continue;
      }
      top.push_back(r);
      next.push_back(b.first);
      next.push_back(b.first + 1);
    }
    if (next.size() == roots.size()) break;  // leaves only
    roots = std::move(next);
  }
  parallel_for(roots.size(), threads, [&](std::size_t t, unsigned) {
    // Post-order by an explicit stack: a node's children first, marked by its
    // second visit.
    std::vector<std::pair<std::uint32_t, bool>> stack{{roots[t], false}};
    stack.reserve(2 * kBinaryStackSize + 2);
    while (!stack.empty()) {
      const auto [i, expanded] = stack.back();
      stack.pop_back();
      const BvhNode& b = tree.nodes[i];
      if (!expanded && !b.is_leaf()) {
        stack.push_back({i, true});
        stack.push_back({b.first + 1, false});
        stack.push_back({b.first, false});
        continue;
      }
      value(i);
    }
  });
  for (std::size_t k = top.size(); k-- > 0;) value(top[k]);
  return true;
}

/// Collapses `tree` (not empty). A binary root that is a leaf becomes a root
/// with one leaf slot. `out`'s memory is reused; the sorted orders' sweep
/// (sweep_below) runs on `threads` threads, the collapse itself on one.
///
/// SlotOrder::most_prims_first is Embree's order ("sort buildrecords for
/// faster shadow ray traversal", bvh_builder_sah.h): an any-hit traversal
/// that goes on with the last hit slot and pops the rest in reverse then
/// visits the hit children fewest triangles first, and a subtree of few
/// triangles under a box as large as its siblings' holds large triangles,
/// the likeliest occluders.
///
/// SlotOrder::most_cover_last refines that rule: the slot visited first is
/// the one whose triangles cover the most of its box per triangle tested. A
/// ray that enters a box of half area A meets, on average over directions,
/// triangles of summed area a there about a / A times (Cauchy's formula for
/// convex bodies), so n * A / a is the triangle tests per hit expected below
/// the slot. Measured with bench/ab_structures.py (7 alternating rounds,
/// --res 192 --reps 5, one thread) against most_prims_first: AO on sponza
/// 1.11x, its shadow rays 1.03x and shadow packets 1.06x; every other scene
/// and column of the six bench-quick scenes within 0.99-1.01x. (By a alone,
/// or by n / A: sponza AO 1.10x and 1.08x; by A / a, or n / min(1, a / A):
/// no gain.)
template <int M>
void collapse_wide(const BinaryTree& tree, WideTree<M>& out, SlotOrder order = SlotOrder::collapse,
                   std::span<const float> prim_area = {}, unsigned threads = 1) {
  static_assert(M >= 2, "a wide node has at least two children");
  out.nodes.clear();
  out.depth = 0;
  if (tree.nodes.empty()) return;
  // Triangles (and their area) below each binary node.
  auto& prims = out.prims;
  auto& key = out.key;
  const bool cover = order == SlotOrder::most_cover_last;
  if (order != SlotOrder::collapse)
    ATRACER_CHECK(sweep_below(tree, out, cover, prim_area, threads), "collapse_wide: most_cover_last needs every triangle's area");
  // Whether slot bin x goes after slot bin y (the sorted orders keep ties in collapse order).
  auto after = [&](std::uint32_t x, std::uint32_t y) { return cover ? key[x] < key[y] : prims[x] < prims[y]; };
  reserve_growing(out.nodes, tree.nodes.size() / (M - 1) + 2);
  struct Task { std::uint32_t bin, wide, depth; };
  std::vector<Task> stack;
  stack.reserve(static_cast<std::size_t>(M) * kBinaryStackSize);
  out.nodes.emplace_back();
  stack.push_back({0, 0, 1});
  while (!stack.empty()) {
    const Task task = stack.back();
    stack.pop_back();
    out.depth = std::max(out.depth, task.depth);
    const BvhNode& b = tree.nodes[task.bin];
    typename WideTree<M>::Node node;
    if (b.is_leaf()) {
      node.child[0] = {task.bin, kInvalidId};
      node.count = 1;
    } else {
      node.child[0] = {b.first, kInvalidId};
      node.child[1] = {b.first + 1, kInvalidId};
      node.count = 2;
      while (node.count < M) {
        int pick = -1;
        float best = -1.0f;
        for (int c = 0; c < node.count; ++c) {
          const BvhNode& n = tree.nodes[node.child[c].bin];
          if (n.is_leaf()) continue;
          const float area = n.bounds.half_area();
          if (area > best) { best = area; pick = c; }
        }
        if (pick < 0) break;
        // The picked child's own children take its slot and the next free one.
        const std::uint32_t first = tree.nodes[node.child[pick].bin].first;
        node.child[pick].bin = first;
        node.child[node.count++] = {first + 1, kInvalidId};
      }
      if (order != SlotOrder::collapse) {
        // Stable insertion sort of at most M slots.
        for (int c = 1; c < node.count; ++c) {
          const auto slot = node.child[c];
          int j = c;
          for (; j > 0 && after(node.child[j - 1].bin, slot.bin); --j) node.child[j] = node.child[j - 1];
          node.child[j] = slot;
        }
      }
    }
    for (int c = 0; c < node.count; ++c) {
      if (tree.nodes[node.child[c].bin].is_leaf()) continue;
      const auto index = static_cast<std::uint32_t>(out.nodes.size());
      out.nodes.emplace_back();
      node.child[c].wide = index;
      stack.push_back({node.child[c].bin, index, task.depth + 1});
    }
    out.nodes[task.wide] = node;
  }
}

}  // namespace atracer
