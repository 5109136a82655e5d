#pragma once
/// \file SBVH: the *shallow* 4-wide BVH of Dammertz, Hanika and Keller 2008
/// ("Shallow bounding volume hierarchies for fast SIMD ray tracing of
/// incoherent rays", the QBVH; alias `qbvh`). Not Stich's spatial-split BVH.
/// Built by collapsing the binned-SAH binary BVH: each node adopts its
/// grandchildren. 128-byte nodes hold the four child boxes in SoA; leaves sit
/// in the parent's child slots and point at SIMD triangle packs.
#include <cstdint>

#include "atracer/accel/accel.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/accel/bvh/binned_sah.h"
#include "atracer/accel/common/slot_nodes.h"

namespace atracer {

/// 128-byte 4-wide node. bounds[2a][c] / bounds[2a+1][c]: child c's min / max
/// on axis a. child[c]: an inner node's index, or kLeafBit | first pack, or
/// kEmptySlot. axis[0] is the split axis between the pairs (0,1) and (2,3),
/// axis[1] and axis[2] those inside each pair (the DHK08 traversal order).
struct alignas(64) QbvhNode {
  float bounds[6][4];
  std::uint32_t child[4];
  std::uint16_t packs[4];  ///< Leaf slots: number of triangle packs.
  std::uint8_t axis[3];
  std::uint8_t pad[5];
  static constexpr std::uint32_t kLeafBit = 0x80000000u;
  static constexpr std::uint32_t kEmptySlot = 0xffffffffu;
};
static_assert(sizeof(QbvhNode) == 128, "the SBVH node is 128 bytes");

class Sbvh final : public SlotTree<Sbvh, QbvhNode, 4> {
 public:
  // Packs of 4 (PackedTree's kPackWidth): 8 measured slower, 9.74 vs 10.38 Mrays/s on dragon.
  std::string name() const override { return "sbvh"; }
  void build(const SceneView& scene, const BuildConfig& config) override;
  std::string describe() const override;
  void load(BlobReader& in, const BuildConfig& config, const SceneView& view) override;


 private:
  friend class TraversalAccel<Sbvh>;
  friend class PackedTree<Sbvh, QbvhNode>;
  friend class SlotTree<Sbvh, QbvhNode, 4>;
  template <bool AnyHit, bool Watertight>
  bool traverse(TraceRay<AnyHit>& ray, Hit* hit, TraversalStats* stats) const;

  BuildScratch scratch_;     ///< Kept for the next build (see BuildScratch).
  BinaryTree tree_scratch_;  ///< The binary tree of the last build, whose memory the next reuses.
};

}  // namespace atracer
