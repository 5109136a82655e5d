#pragma once
/// \file kd-tree: the SAH kd-tree the thesis uses as its traversal-speed
/// reference (after Wald and Havran 2006, "On building fast kd-trees for ray
/// tracing"). 8-byte nodes; a triangle may sit in several leaves. Built with
/// binned SAH over the node's box (triangle boxes clipped to the node, not the
/// exact polygon clipping of the paper), with SAH termination and Havran's
/// depth bound. It cannot be refitted: refit() rebuilds.
#include <bit>
#include <cstdint>

#include "atracer/accel/accel.h"
#include "atracer/accel/common/packed_tree.h"
#include "atracer/accel/kdtree/kdtree_builder.h"
#include "atracer/util/aligned.h"

namespace atracer {

/// 8-byte node. bits 0-1 of word: split axis, or 3 for a leaf. Inner: the
/// below child is the next node, bits 2-31 index the above child, `value` is
/// the split plane. Leaf: bits 2-31 = first triangle pack, `value` holds the
/// pack count's bits.
struct KdNode {
  std::uint32_t word = 0;
  float value = 0;
  static constexpr std::uint32_t kLeaf = 3;
  std::uint32_t axis() const { return word & 3u; }
  bool is_leaf() const { return axis() == kLeaf; }
  std::uint32_t index() const { return word >> 2; }
  std::uint32_t packs() const { return std::bit_cast<std::uint32_t>(value); }
};
static_assert(sizeof(KdNode) == 8, "the kd-tree node is 8 bytes");

class KdTree final : public PackedTree<KdTree, KdNode, 4, false> {
 public:
  static constexpr unsigned kMaxDepth = 64;
  std::string name() const override { return "kdtree"; }
  void build(const SceneView& scene, const BuildConfig& config) override;
  bool supports_refit() const override { return false; }
  /// Rebuilds with the last build's settings (a kd-tree is not refitted).
  void refit(const SceneView& scene) override { build(scene, config_); }
  std::string describe() const override;
  void save(BlobWriter& out) const override;
  void load(BlobReader& in, const BuildConfig& config, const SceneView& view) override;

  std::size_t references() const { return references_; }

 private:
  friend class TraversalAccel<KdTree>;
  template <bool AnyHit, bool Watertight>
  bool traverse(TraceRay<AnyHit>& ray, Hit* hit, TraversalStats* stats) const;
  /// load's check that the loaded tree is one a build over `view` could
  /// leave (see kdtree.cpp); throws in.corrupt(...).
  void check_conservative(const BlobReader& in, const SceneView& view) const;

  BuildConfig config_;
  KdBuildTree tree_scratch_;  ///< The canonical tree of the last build, whose memory the next reuses.
  BuildScratch scratch_;      ///< Its PrimRefs, likewise.
  std::size_t references_ = 0;
};

}  // namespace atracer
