#pragma once
/// \file BIH: the bounding interval hierarchy of Waechter and Keller 2006
/// ("Instant ray tracing: the bounding interval hierarchy"). Binary; a
/// 12-byte node stores one axis and two planes: the left child's maximum and
/// the right child's minimum on that axis. Leaves are nodes of their own.
#include <bit>
#include <cstdint>

#include "atracer/accel/accel.h"
#include "atracer/accel/bih/bih_builder.h"
#include "atracer/accel/common/packed_tree.h"
#include "atracer/util/aligned.h"

namespace atracer {

/// 12-byte node. bits 0-1 of `word`: axis 0-2, or 3 for a leaf; bits 2-31: an
/// inner node's left child (the right child follows it), or a leaf's first
/// triangle pack. clip[0] = left child's max, clip[1] = right child's min on
/// the axis; a leaf keeps its pack count in clip[0]'s bits.
struct BihNode {
  std::uint32_t word = 0;
  float clip[2] = {0, 0};
  static constexpr std::uint32_t kLeaf = 3;
  std::uint32_t axis() const { return word & 3u; }
  bool is_leaf() const { return axis() == kLeaf; }
  std::uint32_t index() const { return word >> 2; }
  std::uint32_t packs() const { return std::bit_cast<std::uint32_t>(clip[0]); }
};
static_assert(sizeof(BihNode) == 12, "the BIH node is 12 bytes");

class Bih final : public PackedTree<Bih, BihNode> {
 public:
  static constexpr unsigned kMaxDepth = kBihMaxDepth;
  static constexpr unsigned kStackSize = kMaxDepth + 40;
  std::string name() const override { return "bih"; }
  void build(const SceneView& scene, const BuildConfig& config) override;
  std::string describe() const override;
  void save(BlobWriter& out) const override;
  void load(BlobReader& in, const BuildConfig& config, const SceneView& view) override;


 private:
  friend class TraversalAccel<Bih>;
  friend class PackedTree<Bih, BihNode>;
  /// Boxes (or planes) of every node from the leaves' pack bounds up, and sah_cost_.
  void sweep();
  template <bool AnyHit, bool Watertight>
  bool traverse(TraceRay<AnyHit>& ray, Hit* hit, TraversalStats* stats) const;

  BihTree tree_scratch_;  ///< The canonical tree of the last build, whose memory the next reuses.
  BuildScratch scratch_;  ///< Kept for the next build (see BuildScratch); its ids must live until the packs are filled.
};

}  // namespace atracer
