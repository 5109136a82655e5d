#pragma once
/// \file SBIH: the thesis's shallow 4-wide bounding interval hierarchy. An
/// inner node stores one split axis and, per child, a min and a max plane on
/// it; the outer planes (child 0's min, child 3's max) are those of the box
/// the hierarchy implies, so a 32-byte node holds three of each. Leaves are
/// nodes of their own. Built with the 4-way binned SAH (four_way_sah.h).
#include <cstdint>

#include "atracer/accel/accel.h"
#include "atracer/accel/common/packed_tree.h"
#include "atracer/accel/sbih/four_way_sah.h"

namespace atracer {

/// 32-byte node, as in the thesis: `float min[3], max[3]; int ref; int data;`.
/// Inner: children ref .. ref + 3 along axis (data bits 0-1); child c spans
/// [min[c-1], max[c]] with min[-1] = -inf and max[3] = +inf (the implied box).
/// Leaf (data bit 31): ref = first triangle pack, data bits 0-30 = pack count.
struct SbihNode {
  float min[3];
  float max[3];
  std::uint32_t ref;
  std::uint32_t data;
  static constexpr std::uint32_t kLeafBit = 0x80000000u;
  bool is_leaf() const { return (data & kLeafBit) != 0; }
  std::uint32_t axis() const { return data & 3u; }
  std::uint32_t packs() const { return data & ~kLeafBit; }
};
static_assert(sizeof(SbihNode) == 32, "the SBIH node is 32 bytes");

class Sbih final : public PackedTree<Sbih, SbihNode, kFourWayPack> {
 public:
  static constexpr unsigned kStackSize = 3 * kFourWayMaxDepth + 4;
  std::string name() const override { return "sbih"; }
  void build(const SceneView& scene, const BuildConfig& config) override;
  std::string describe() const override;
  void save(BlobWriter& out) const override;
  void load(BlobReader& in, const BuildConfig& config, const SceneView& view) override;


 private:
  friend class TraversalAccel<Sbih>;
  friend class PackedTree<Sbih, SbihNode, kFourWayPack>;
  /// Boxes (or planes) of every node from the leaves' pack bounds up, and sah_cost_.
  void sweep();
  template <bool AnyHit, bool Watertight>
  bool traverse(TraceRay<AnyHit>& ray, Hit* hit, TraversalStats* stats) const;

  BuildScratch scratch_;      ///< Kept for the next build (see BuildScratch).
  FourWayTree tree_scratch_;  ///< The 4-way tree of the last build, whose memory the next reuses.
};

}  // namespace atracer
