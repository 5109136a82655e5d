#pragma once
/// \file The BIH builder of Waechter and Keller 2006, apart from any node
/// encoding (as build_binned_sah is for the BVHs): it sees only PrimRefs and
/// leaves a canonical tree that Bih::build encodes into 12-byte BihNodes.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "atracer/core/prim_ref.h"
#include "atracer/util/aligned.h"

namespace atracer {

/// Deeper nodes split at the object median.
inline constexpr unsigned kBihMaxDepth = 96;

/// A node as the builder leaves it. Inner (axis 0-2): children `index` and
/// `index + 1`; clip[0] is the left child's max and clip[1] the right child's
/// min on the axis. Leaf (axis kLeaf): the references ids[index, index + count).
struct BihBuildNode {
  static constexpr std::uint32_t kLeaf = 3;
  std::uint32_t axis = kLeaf, index = 0, count = 0;
  float clip[2] = {0, 0};
  bool is_leaf() const { return axis == kLeaf; }
};

/// The builder's output: nodes[0] is the root (children follow their parent
/// in the array); depth counts levels from 1 at the root.
struct BihTree {
  std::vector<BihBuildNode> nodes;
  unsigned depth = 0;
};

/// Builds over refs[0..n) (each triangle's box, and a centroid the splits
/// compare: the BIH uses the box's centre), permuting ids[0..n) so that every
/// leaf's references are contiguous. Global heuristic: halve the split box
/// (at first `box`) on its longest axis; coincident centres, or depth
/// kBihMaxDepth, split at the object median instead. Leaves hold at most
/// max_leaf references. Runs on `threads` threads
/// (common/build_tasks.h); the tree does not depend on their number. `tmp`
/// is scratch kept by the caller.
void build_bih(const PrimRef* refs, std::uint32_t* ids, std::uint32_t n, const BBox& box, std::uint32_t max_leaf, unsigned threads,
               ScratchBytes& tmp, BihTree& out);

}  // namespace atracer
