#pragma once
/// \file The canonical binary BVH and its binned-SAH builder (Wald 2007,
/// "On fast construction of SAH-based bounding volume hierarchies"). The BVH
/// uses it directly; wider layouts (SBVH) convert from it.
#include <algorithm>
#include <bit>
#include <cstdint>
#include <span>
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/core/prim_ref.h"
#include "atracer/simd/simd.h"
#include "atracer/util/aligned.h"

namespace atracer {

struct BuildScratch;

/// 32-byte BVH node. count > 0: a leaf over prim_ids[first, first + count).
/// count == 0: an inner node whose children are nodes first and first + 1.
struct BvhNode {
  BBox bounds;
  std::uint32_t first = 0;
  std::uint32_t count = 0;
  bool is_leaf() const { return count != 0; }
};
static_assert(sizeof(BvhNode) == 32, "the thesis's BVH node is 32 bytes");

/// Nodes in depth-first order from the root (node 0); a child's index is
/// always greater than its parent's, so a reverse sweep is a post-order.
struct BinaryTree {
  AlignedVector<BvhNode> nodes;
  AlignedVector<std::uint32_t> prim_ids;  ///< Leaf order: a permutation of 0..n-1.
  unsigned depth = 0;                   ///< Levels (a lone root leaf is 1).
  std::size_t leaves = 0;
};

/// A node a task-parallel build split on its own, laid out (BuildTasks::
/// lay_out's split callback): `node` an inner node over `bounds` whose
/// children are nodes first and first + 1 (room made for them), at `depth`.
inline void lay_out_split_node(BinaryTree& out, std::uint32_t node, std::uint32_t first, const BBox& bounds, unsigned depth) {
  out.depth = std::max(out.depth, depth);
  out.nodes.resize(first + 2);
  BvhNode& n = out.nodes[node];
  n.bounds = bounds;
  n.first = first;
  n.count = 0;
}

/// Below this depth splits are SAH; deeper nodes split at the object median,
/// which bounds depth by this plus log2(n) whatever the input.
inline constexpr unsigned kSahDepthLimit = 64;
/// Traversal stack entries a BinaryTree can need.
inline constexpr unsigned kBinaryStackSize = kSahDepthLimit + 40;

/// How the builder ends a branch. The thesis's rule (pack 0): a node with at
/// most `max_leaf` references becomes a leaf. SAH termination (pack W > 0):
/// such a node becomes a leaf only where that is no dearer than its best
/// split, with every count in the SAH (leaf and split alike) taken in packs of
/// W triangles, the unit the SIMD leaf test pays for (Embree's block size).
struct LeafRule {
  unsigned pack = 0;
};

/// A reference as the builder sorts it, 32 bytes (Embree's PrimRef): the
/// box's corners as SIMD vectors, the primitive's index in the bits of lo's
/// fourth lane, hi's fourth lane 0. It bins at its box's centre. Builds that
/// start from triangles write these directly (make_build_refs), so that the
/// references exist once: no PrimRef array beside them, and no second array
/// to scatter into (the big nodes' partitions are in place).
struct alignas(16) BuildRef {
  simd::vfloat<4> lo, hi;
  void set(const BBox& b, std::uint32_t id) {
    lo.v = simd::vfloat<4>::native{b.lo.x, b.lo.y, b.lo.z, std::bit_cast<float>(id)};
    hi.v = simd::vfloat<4>::native{b.hi.x, b.hi.y, b.hi.z, 0.0f};
  }
  std::uint32_t id() const { return std::bit_cast<std::uint32_t>(lo[3]); }
};
static_assert(sizeof(BuildRef) == 32, "a build reference is 32 bytes");

/// Room for n references in `scratch`, not initialised: the caller sets each
/// (BuildRef::set, id i for the i-th), then builds from them.
BuildRef* build_refs(BuildScratch& scratch, std::size_t n);

/// Builds from the first n references of `scratch` (build_refs), which it
/// reorders; as the PrimRef form below otherwise.
void build_binned_sah(std::size_t n, const BuildConfig& config, BinaryTree& out, BuildScratch& scratch, LeafRule leaf = {});

/// Builds with binned SAH over `config.bins` bins per axis. A node with more
/// than `config.max_leaf` references is split at the cheapest bin boundary
/// over the three axes (object median when all centroids coincide); smaller
/// ones become leaves as `leaf` says. Partitions the references in place with
/// an explicit stack; all memory is reserved up front. Binning places a
/// reference at its box's centre (`PrimRef::centroid` is for the BIH, SBIH
/// and kd-tree builders). `scratch` (optional) is memory kept from an
/// earlier build.
void build_binned_sah(std::span<const PrimRef> refs, const BuildConfig& config, BinaryTree& out,
                      BuildScratch* scratch = nullptr, LeafRule leaf = {});

/// SAH cost of a tree: sum over nodes of area ratio x (K_T inner, K_I x count leaves).
double sah_cost(const BinaryTree& tree, const BuildConfig& config);

}  // namespace atracer
