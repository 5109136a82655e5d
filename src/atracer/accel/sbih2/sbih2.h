#pragma once
/// \file SBIH2: the SBIH with leaves held in the parent's child slots, in
/// 64-byte nodes (`float min[4], max[4]; int ref[4]; int count[4];` with the
/// two bits of the split axis in count[0]'s top bits). Same 4-way build.
/// sbih2x8 and sbih2x16 are the same hierarchy 8 and 16 wide (the thesis's
/// future work): 128- and 256-byte nodes whose intervals are clipped at
/// once on vfloat<8> / vfloat<16>.
#include <cstdint>
#include <string>

#include "atracer/accel/accel.h"
#include "atracer/accel/common/packed_tree.h"
#include "atracer/accel/sbih/four_way_sah.h"

namespace atracer {

/// A K-wide node (64 bytes for K = 4). Child c spans [min[c], max[c]] on the
/// node's axis. count[c] bits 0-29: 0 for an inner child (ref[c] = node
/// index), else a leaf's pack count + 1 with ref[c] = first pack (a count of
/// 1 is an empty slot). Bits 30-31 of count[0]: the axis.
template <int K>
struct alignas(64) Sbih2NodeW {
  static constexpr int kWidth = K;
  float min[K];
  float max[K];
  std::uint32_t ref[K];
  std::uint32_t count[K];
  static constexpr std::uint32_t kCountMask = 0x3fffffffu;
  std::uint32_t axis() const { return count[0] >> 30; }
  bool is_leaf(int c) const { return (count[c] & kCountMask) != 0; }
  std::uint32_t packs(int c) const { return (count[c] & kCountMask) - 1; }
};
using Sbih2Node = Sbih2NodeW<4>;
static_assert(sizeof(Sbih2Node) == 64, "the SBIH2 node is 64 bytes");
static_assert(sizeof(Sbih2NodeW<8>) == 128 && sizeof(Sbih2NodeW<16>) == 256);

/// SBIH2 of K-wide nodes: Sbih2 (K = 4, the thesis's), Sbih2x8, Sbih2x16.
template <int K>
class Sbih2T final : public PackedTree<Sbih2T<K>, Sbih2NodeW<K>, kFourWayPack> {
  using Base = PackedTree<Sbih2T<K>, Sbih2NodeW<K>, kFourWayPack>;

 public:
  using Node = Sbih2NodeW<K>;
  using Base::kPackWidth;
  static constexpr unsigned kStackSize = (K - 1) * kFourWayMaxDepth + 4;
  std::string name() const override { return K == 4 ? "sbih2" : "sbih2x" + std::to_string(K); }
  void build(const SceneView& scene, const BuildConfig& config) override;
  std::string describe() const override;
  void save(BlobWriter& out) const override;
  void load(BlobReader& in, const BuildConfig& config, const SceneView& view) override;

  bool root_is_leaf() const { return root_leaf_; }

 private:
  friend class TraversalAccel<Sbih2T>;
  friend class PackedTree<Sbih2T, Node, kFourWayPack>;
  using Base::box_;
  using Base::depth_;
  using Base::leaves_;
  using Base::nodes_;
  using Base::tris_;
  using Base::threads_;
  using Base::cost_traversal_;
  using Base::cost_intersect_;
  using Base::sah_cost_;
  using Base::take_config;
  using Base::save_tree;
  using Base::load_tree;
  /// Boxes (or planes) of every node from the leaves' pack bounds up, and sah_cost_.
  void sweep();
  template <bool AnyHit, bool Watertight>
  bool traverse(TraceRay<AnyHit>& ray, Hit* hit, TraversalStats* stats) const;

  BuildScratch scratch_;      ///< Kept for the next build (see BuildScratch).
  FourWayTree tree_scratch_;  ///< The 4-way tree of the last build, whose memory the next reuses.
  bool root_leaf_ = false;  ///< A scene small enough for one leaf: node 0 holds it in slot 0.
};

using Sbih2 = Sbih2T<4>;
using Sbih2x8 = Sbih2T<8>;
using Sbih2x16 = Sbih2T<16>;
extern template class Sbih2T<4>;
extern template class Sbih2T<8>;
extern template class Sbih2T<16>;

}  // namespace atracer
