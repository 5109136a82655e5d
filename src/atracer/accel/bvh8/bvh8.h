#pragma once
/// \file BVH8: an 8-wide BVH for AVX2/AVX-512 (issue 11). The binned-SAH
/// binary tree is collapsed into 8-wide nodes that adopt the child of largest
/// surface area first (collapse_wide), then encoded: 256-byte nodes hold the
/// eight child boxes in SoA, tested with one vfloat<8> slab test; leaves sit
/// in the parent's child slots and point at SIMD triangle packs.
/// Closest hit visits the hit children nearest first (sorted by entry
/// distance, the nearest taken without touching the stack); any hit does not
/// order them and stops at the first hit.
#include <cstdint>

#include "atracer/accel/accel.h"
#include "atracer/accel/bvh/binned_sah.h"
#include "atracer/accel/common/slot_nodes.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/accel/common/wide_collapse.h"
#include "atracer/simd/simd.h"

namespace atracer {

/// 256-byte 8-wide node. bounds[2a][c] / bounds[2a+1][c]: child c's min / max
/// on axis a (an empty slot: +inf / -inf, which no ray enters). child[c]: an
/// inner node's index, or kLeafBit | first pack, or kEmptySlot.
struct alignas(64) Bvh8Node {
  static constexpr int kWidth = 8;
  float bounds[6][kWidth];
  std::uint32_t child[kWidth];
  std::uint16_t packs[kWidth];  ///< Leaf slots: number of triangle packs.
  std::uint8_t pad[16];
  static constexpr std::uint32_t kLeafBit = 0x80000000u;
  static constexpr std::uint32_t kEmptySlot = 0xffffffffu;
};
static_assert(sizeof(Bvh8Node) == 256, "the BVH8 node is four cache lines");

class Bvh8 final : public SlotTree<Bvh8, Bvh8Node, 8> {
 public:
  // kPackWidth (PackedTree's third argument) is 8: triangles per leaf pack,
  // tested at once (and the SAH's leaf unit). Against packs of 4, one thread:
  // primary rays 0.99x -> 1.26x Embree on kitchen and 0.87x -> 1.01x on
  // sponza, AO 0.72x -> 0.83x on kitchen.
  /// The fewest bins bvh8 builds with (`-bn` may ask for more): against 8,
  /// primary rays 0.79x -> 0.88x Embree on sponza, 0.90x -> 1.09x on kitchen.
  static constexpr unsigned kMinBins = 32;
  /// K_T of a `--quality high` build, as a fraction of the caller's: the
  /// binary SAH charges every binary node K_T, but the collapse tests about
  /// three binary levels in one eight-wide slab test, cheaper than one pack
  /// of 8 triangles (a pack costs about 1.15 wide-node visits on Sponza's
  /// primary rays). With spatial splits the full K_T kept leaves of 9-16
  /// clipped references whose split halves' areas sum to 1.0-1.3 of the
  /// node's: Sponza's primary rays tested 5.1 packs per ray against 2.9 with
  /// object splits. At 0.7: 2.85 packs, primary rays 1.10-1.15x faster,
  /// shadow, AO and diffuse unchanged (docs/results/quality-high.md). Medium
  /// keeps the full K_T: on the scans (dragon, bunny, armadillo) 0.7 traced
  /// no faster and built 10% slower.
  static constexpr float kHighTraversalCost = 0.7f;
  std::string name() const override { return "bvh8"; }
  void build(const SceneView& scene, const BuildConfig& config) override;
  std::string describe() const override;
  /// Rays per packet of the batch calls: 16 with AVX-512, else 8 (simd::kWideLanes).
  static constexpr int kPacket = simd::kWideLanes;
  /// Packets of kPacket rays (see trace_packet); a packet whose rays do not
  /// all share their direction signs goes ray by ray.
  void intersect_batch(std::span<Ray> rays, std::span<Hit> hits, TraversalStats* stats = nullptr) const override;
  void occluded_batch(std::span<const Ray> rays, std::span<std::uint8_t> occluded,
                      TraversalStats* stats = nullptr) const override;
  void load(BlobReader& in, const BuildConfig& config, const SceneView& view) override;


 private:
  friend class TraversalAccel<Bvh8>;
  friend class PackedTree<Bvh8, Bvh8Node, 8>;
  friend class SlotTree<Bvh8, Bvh8Node, 8>;
  /// Traversal stack: each level pushes at most kWidth - 1 entries, and the
  /// wide tree is no deeper than the binary one.
  static constexpr unsigned kStackSize = (Bvh8Node::kWidth - 1) * kBinaryStackSize + 1;
  /// Writes the node array from the collapsed tree (the encoding step).
  void encode(const BinaryTree& tree, const WideTree<Bvh8Node::kWidth>& wide);
  template <bool AnyHit, bool Watertight>
  bool traverse(TraceRay<AnyHit>& ray, Hit* hit, TraversalStats* stats) const;
  /// traverse() from inner node `start` down (counts no ray): what a
  /// packet's few remaining rays take for the rest of a subtree.
  template <bool AnyHit, bool Watertight>
  bool traverse_from(std::uint32_t start, TraceRay<AnyHit>& ray, Hit* hit, TraversalStats* stats) const;
  /// One packet of n <= kPacket rays traversed together; false (and nothing
  /// traced) where the packet cannot be: see bvh8_packet.cpp.
  template <bool AnyHit, bool Watertight>
  bool trace_packet(Ray* rays, Hit* hits, std::uint8_t* occ, unsigned n, TraversalStats* stats) const;
  template <bool AnyHit>
  void batch(Ray* rays, Hit* hits, std::uint8_t* occ, std::size_t n, TraversalStats* stats) const;

  BuildScratch scratch_;                      ///< Kept for the next build (see BuildScratch).
  BinaryTree tree_scratch_;                   ///< The last build's binary tree, whose memory the next reuses.
  WideTree<Bvh8Node::kWidth> wide_scratch_;   ///< Likewise for the collapsed tree.
};

}  // namespace atracer
