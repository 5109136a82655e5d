#pragma once
/// \file The kd-tree builder apart from its node encoding (as
/// build_binned_sah is for the BVHs): binned SAH over the node's box with
/// references clipped to it, SAH termination (a 20% bonus for cutting off
/// empty space) and the depth bound 8 + 1.3 log2 n. It sees only PrimRefs and
/// leaves a canonical tree that KdTree::build encodes into 8-byte KdNodes.
#include <cstdint>
#include <span>
#include <vector>

#include "atracer/accel/config.h"
#include "atracer/core/prim_ref.h"

namespace atracer {

/// A node as the builder leaves it, in depth-first order: an inner node's
/// below child is the next node and `index` the above child; a leaf (axis
/// kLeaf) holds ids[index, index + count) of its tree.
struct KdBuildNode {
  static constexpr std::uint32_t kLeaf = 3;
  std::uint32_t axis = kLeaf, index = 0, count = 0;
  float plane = 0;
  bool is_leaf() const { return axis == kLeaf; }
};

struct KdBuildTree {
  std::vector<KdBuildNode> nodes;  ///< nodes[0] is the root.
  std::vector<std::uint32_t> ids;  ///< The leaves' references, leaf after leaf (a triangle may be in several).
  unsigned depth = 0;              ///< Levels, 1 at the root.
};

/// Builds over refs (only their bounds are read; the refs' order is the
/// triangle ids) inside `box`, with config's bins, max_leaf and SAH costs,
/// nodes no deeper than max_depth, on `threads` threads
/// (common/build_tasks.h). The tree does not depend on their number.
void build_kdtree(std::span<const PrimRef> refs, const BBox& box, const BuildConfig& config, unsigned max_depth, unsigned threads,
                  KdBuildTree& out);

}  // namespace atracer
