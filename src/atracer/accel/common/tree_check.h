#pragma once
/// \file Validation of node arrays read from a saved structure. Traversal and
/// refit trust their indices, so a loaded tree must be a real tree: every
/// child index in range and greater than its parent's (the builders' order),
/// every node reached exactly once from node 0, and no deeper than the
/// fixed traversal and refit stacks allow. Leaves are checked by the caller.
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "atracer/util/blob.h"

namespace atracer {

/// Walks the tree of `node_count` nodes from node 0. `children(node, child)`
/// calls `child(index)` for each inner child of `node` (and checks the node's
/// own fields and leaves, throwing in.corrupt(...)). Returns the depth in
/// nodes (1 for a lone root).
template <class Children>
unsigned check_tree(const BlobReader& in, std::size_t node_count, unsigned max_depth, Children&& children) {
  if (node_count == 0) return 0;
  std::vector<char> seen(node_count, 0);
  std::vector<std::pair<std::uint32_t, unsigned>> stack{{0u, 1u}};
  std::size_t reached = 0;
  unsigned depth = 0;
  seen[0] = 1;
  while (!stack.empty()) {
    const std::uint32_t node = stack.back().first;  // (not a structured binding: clang 14 cannot capture one)
    const unsigned d = stack.back().second;
    stack.pop_back();
    ++reached;
    depth = std::max(depth, d);
    if (d > max_depth) throw in.corrupt("the tree is deeper than " + std::to_string(max_depth) + " levels");
    children(node, [&](std::uint64_t child) {
      if (child >= node_count || child <= node)
        throw in.corrupt("node " + std::to_string(node) + " has child " + std::to_string(child) + " (of " +
                         std::to_string(node_count) + " nodes; children follow their parents)");
      if (seen[child]) throw in.corrupt("node " + std::to_string(child) + " has two parents");
      seen[child] = 1;
      stack.emplace_back(static_cast<std::uint32_t>(child), d + 1);
    });
  }
  if (reached != node_count)
    throw in.corrupt(std::to_string(node_count - reached) + " of " + std::to_string(node_count) + " nodes are unreachable");
  return depth;
}

/// Checks that packs [first, first + count) lie within `pack_count`.
inline void check_pack_range(const BlobReader& in, std::uint64_t first, std::uint64_t count, std::size_t pack_count) {
  if (first > pack_count || count > pack_count - first)
    throw in.corrupt("a leaf refers to packs " + std::to_string(first) + "+" + std::to_string(count) + " of " +
                     std::to_string(pack_count));
}

}  // namespace atracer
