#pragma once
/// \file SBIH2: the SBIH with leaves held in the parent's child slots, in
/// 64-byte nodes (`float min[4], max[4]; int ref[4]; int count[4];` with the
/// two bits of the split axis in count[0]'s top bits). Same 4-way build.
#include <cstdint>

#include "atracer/accel/accel.h"
#include "atracer/accel/common/packed_tree.h"
#include "atracer/accel/sbih/four_way_sah.h"

namespace atracer {

/// 64-byte node. Child c spans [min[c], max[c]] on the node's axis. count[c]
/// bits 0-29: 0 for an inner child (ref[c] = node index), else a leaf's pack
/// count + 1 with ref[c] = first pack (a count of 1 is an empty slot).
/// Bits 30-31 of count[0]: the axis.
struct alignas(64) Sbih2Node {
  float min[4];
  float max[4];
  std::uint32_t ref[4];
  std::uint32_t count[4];
  static constexpr std::uint32_t kCountMask = 0x3fffffffu;
  std::uint32_t axis() const { return count[0] >> 30; }
  bool is_leaf(int c) const { return (count[c] & kCountMask) != 0; }
  std::uint32_t packs(int c) const { return (count[c] & kCountMask) - 1; }
};
static_assert(sizeof(Sbih2Node) == 64, "the SBIH2 node is 64 bytes");

class Sbih2 final : public PackedTree<Sbih2, Sbih2Node> {
 public:
  static constexpr unsigned kStackSize = 3 * kFourWayMaxDepth + 4;
  std::string name() const override { return "sbih2"; }
  void build(const SceneView& scene, const BuildConfig& config) override;
  std::string describe() const override;
  void save(BlobWriter& out) const override;
  void load(BlobReader& in, const BuildConfig& config, const SceneView& view) override;

  bool root_is_leaf() const { return root_leaf_; }

 private:
  friend class TraversalAccel<Sbih2>;
  friend class PackedTree<Sbih2, Sbih2Node>;
  /// Boxes (or planes) of every node from the leaves' pack bounds up, and sah_cost_.
  void sweep();
  template <bool AnyHit, bool Watertight>
  bool traverse(Ray& ray, Hit* hit, TraversalStats* stats) const;

  BuildScratch scratch_;      ///< Kept for the next build (see BuildScratch).
  FourWayTree tree_scratch_;  ///< The 4-way tree of the last build, whose memory the next reuses.
  bool root_leaf_ = false;  ///< A scene small enough for one leaf: node 0 holds it in slot 0.
};

}  // namespace atracer
