#pragma once
/// \file The 4-way binned-SAH build of the shallow interval hierarchies (thesis
/// section 2.2.2): per node and axis, bin the centroids, find the best SAH
/// split, then the best split of each side; all three planes lie on the SAME
/// axis. The axis with the lowest cost wins and the references are
/// partitioned into four groups. SBIH and SBIH2 convert from this tree.
/// The same build makes 8- and 16-way trees (`width`: sbih2x8, sbih2x16):
/// width - 1 planes on one axis, the thesis's rule applied recursively
/// (split, split each side, ...) or the dynamic programme to `width` groups.
#include <cstdint>
#include <span>
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/core/prim_ref.h"
#include "atracer/util/aligned.h"

namespace atracer {

/// A node of the canonical 4-ary tree. Leaf: prim_ids[first, first + count).
/// Inner: children child[0..width) (consecutive indices), ordered along `axis`;
/// a child may be an empty leaf (count 0) when a side could not be split.
struct FourWayNode {
  BBox bounds;
  std::uint32_t first = 0, count = 0;
  std::uint32_t child = 0;  ///< First of `width` consecutive children (inner nodes).
  int axis = -1;            ///< -1: leaf.
  bool is_leaf() const { return axis < 0; }
};

struct FourWayTree {
  AlignedVector<FourWayNode> nodes;  ///< Root 0; children follow their parent.
  AlignedVector<std::uint32_t> prim_ids;
  /// The big nodes' partition buffer (one id a reference), kept for the next build.
  ScratchBytes tmp;
  unsigned depth = 0;
  std::size_t leaves = 0;
  unsigned width = 4;  ///< Children per inner node.
};

/// Nodes this deep split at the object median into quarters (bounds the depth).
inline constexpr unsigned kFourWaySahDepthLimit = 48;
inline constexpr unsigned kFourWayMaxDepth = kFourWaySahDepthLimit + 20;
/// Triangles per leaf pack of the structures on this build (sbih, sbih2,
/// sbih2x8, sbih2x16). 8, not 4: their leaves hold up to max_leaf (16)
/// triangles, and at one thread on AVX2 packs of 8 render 5-25% faster
/// on the bench-quick scenes (docs/results/split.md, "leaf packs").
inline constexpr int kFourWayPack = 8;
/// The widest node the build makes.
inline constexpr unsigned kMaxIntervalWidth = 16;

/// width: children per inner node, 4, 8 or 16 (else Error).
void build_four_way_sah(std::span<const PrimRef> refs, const BuildConfig& config, FourWayTree& out, unsigned width = 4);

}  // namespace atracer
