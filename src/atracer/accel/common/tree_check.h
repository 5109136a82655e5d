#pragma once
/// \file Validation of node arrays read from a saved structure. Traversal and
/// refit trust their indices, so a loaded tree must be a real tree: every
/// child index in range and greater than its parent's (the builders' order),
/// every node reached exactly once from node 0, and no deeper than the
/// fixed traversal and refit stacks allow. Leaves are checked by the caller,
/// through LeafCheck (the PackedTree structures and brute force) or
/// check_permutation (bvh): every saved count and id must be what a build
/// writes, since a forged file may carry a recomputed checksum.
#include <cstdint>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "atracer/accel/common/packed_triangles.h"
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

/// Checks that `ids` is a permutation of 0..triangles-1: a build orders
/// every triangle exactly once.
inline void check_permutation(const BlobReader& in, std::span<const std::uint32_t> ids, std::size_t triangles) {
  std::vector<char> seen(triangles, 0);
  for (const std::uint32_t id : ids) {
    if (id >= triangles) throw in.corrupt("triangle id " + std::to_string(id) + " of " + std::to_string(triangles));
    if (seen[id]) throw in.corrupt("the triangle ids are not a permutation: id " + std::to_string(id) + " appears twice");
    seen[id] = 1;
  }
  if (ids.size() != triangles)
    throw in.corrupt("the triangle ids are not a permutation: " + std::to_string(ids.size()) + " ids for " +
                     std::to_string(triangles) + " triangles");
}

/// Checks that `ids` holds every triangle of 0..triangles-1 at least once
/// and no more than `most` ids in all: the order a spatial-split build
/// writes (`--quality high`: a triangle a cut crosses is in two leaves).
inline void check_covers(const BlobReader& in, std::span<const std::uint32_t> ids, std::size_t triangles, std::size_t most) {
  if (ids.size() < triangles || ids.size() > most)
    throw in.corrupt("the tree orders " + std::to_string(ids.size()) + " references to " + std::to_string(triangles) +
                     " triangles (a spatial-split build makes " + std::to_string(triangles) + " to " + std::to_string(most) + ")");
  std::vector<char> seen(triangles, 0);
  std::size_t distinct = 0;
  for (const std::uint32_t id : ids) {
    if (id >= triangles) throw in.corrupt("triangle id " + std::to_string(id) + " of " + std::to_string(triangles));
    distinct += seen[id] ? 0 : 1;
    seen[id] = 1;
  }
  if (distinct != triangles) {
    std::size_t missing = 0;
    while (seen[missing]) ++missing;
    throw in.corrupt("triangle " + std::to_string(missing) + " is in no leaf");
  }
}

/// Compares a saved count with the one the loaded arrays give ("the leaf count", "leaves").
inline void check_count(const BlobReader& in, const char* what, std::uint64_t saved, std::uint64_t counted, const char* unit) {
  if (saved != counted)
    throw in.corrupt(std::string(what) + " is " + std::to_string(saved) + " but the tree holds " + std::to_string(counted) + " " +
                     unit);
}

/// The leaves of a loaded PackedTree, reported by the node check as it walks
/// the tree (leaf()), then checked as a whole (finish()): each leaf's packs in
/// range and no pack in two leaves or in none (so the work is one visit per
/// pack), the leaf count, and the triangle ids: with TriangleRefs::once (every
/// structure but the kd-tree) each triangle in exactly one leaf lane; the
/// kd-tree may reference a triangle several times, so there only the
/// reference count is checked (each id is < the triangle count already:
/// PackedTriangles::load); a tree with spatial splits (`--quality high`)
/// may too, but must hold every triangle (TriangleRefs::at_least_once).
enum class TriangleRefs { once, at_least_once, any };
template <int W>
class LeafCheck {
 public:
  LeafCheck(const BlobReader& in, const PackedTriangles<W>& tris, std::size_t triangles, TriangleRefs refs)
      : in_(in), tris_(tris), owned_(tris.pack_count(), 0), refs_(refs) {
    if (refs != TriangleRefs::any) seen_.assign(triangles, 0);
  }

  /// A leaf of packs [first, first + packs) (packs may be 0: an empty leaf).
  void leaf(std::uint64_t first, std::uint64_t packs) {
    check_pack_range(in_, first, packs, owned_.size());
    ++leaves_;
    if (packs > 0) ++filled_leaves_;
    for (std::uint64_t p = first; p < first + packs; ++p) {
      if (owned_[p]) throw in_.corrupt("pack " + std::to_string(p) + " is in two leaves");
      owned_[p] = 1;
      for (int l = 0; l < W; ++l) {
        const std::uint32_t id = tris_.id(p, l);
        if (id == kInvalidId) continue;
        ++references_;
        if (refs_ == TriangleRefs::any) continue;
        if (seen_[id] && refs_ == TriangleRefs::once)
          throw in_.corrupt("the triangle ids are not a permutation: id " + std::to_string(id) + " appears twice");
        if (!seen_[id]) ++distinct_;
        seen_[id] = 1;
      }
    }
  }

  /// After the walk: every pack in a leaf, every triangle in one (or more),
  /// and the saved leaf count, which counts the leaves without packs only
  /// where `empty_leaves_count` (sbih2 counts its filled slots).
  void finish(std::uint64_t saved_leaves, bool empty_leaves_count) const {
    for (std::size_t p = 0; p < owned_.size(); ++p)
      if (!owned_[p]) throw in_.corrupt("pack " + std::to_string(p) + " of " + std::to_string(owned_.size()) + " is in no leaf");
    if (refs_ != TriangleRefs::any && distinct_ != seen_.size()) {
      std::size_t missing = 0;
      while (seen_[missing]) ++missing;
      throw in_.corrupt("the triangle ids are not a permutation: triangle " + std::to_string(missing) + " is in no leaf");
    }
    check_count(in_, "the leaf count", saved_leaves, empty_leaves_count ? leaves_ : filled_leaves_, "leaves");
  }
  /// The non-padding lanes of all leaves (the kd-tree's reference count).
  std::uint64_t references() const { return references_; }

 private:
  const BlobReader& in_;
  const PackedTriangles<W>& tris_;
  std::vector<char> owned_;
  std::vector<char> seen_;
  TriangleRefs refs_;
  std::uint64_t leaves_ = 0, filled_leaves_ = 0, references_ = 0, distinct_ = 0;
};

}  // namespace atracer
