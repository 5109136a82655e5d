#pragma once
/// \file Binary BVH (thesis: "BVH"): binned SAH (or, `--quality high`, the
/// split BVH: spatial_sah.h), 32-byte nodes, leaves in their own nodes,
/// linear-time refit, ordered stack traversal.
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/accel/common/slot_corners.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/accel/bvh/binned_sah.h"

namespace atracer {

class Bvh final : public TraversalAccel<Bvh> {
 public:
  std::string name() const override { return "bvh"; }
  void build(const SceneView& scene, const BuildConfig& config) override;
  void refit(const SceneView& scene) override;
  MemoryStats memory() const override;
  std::size_t node_count() const override { return tree_.nodes.size(); }
  std::string describe() const override;
  bool supports_save() const override { return true; }
  void save(BlobWriter& out) const override;
  void load(BlobReader& in, const BuildConfig& config, const SceneView& view) override;
  BuildQuality tree_quality() const override { return quality_; }

  /// The tree, for invariant tests and for layouts converted from it.
  const BinaryTree& tree() const { return tree_; }

 private:
  friend class TraversalAccel<Bvh>;
  template <bool AnyHit, bool Watertight>
  bool traverse(TraceRay<AnyHit>& ray, Hit* hit, TraversalStats* stats) const;

  /// tris_[i] = the scene's triangle prim_ids[i], for every i (a build's gather).
  void load_triangles(const SceneView& scene);
  BinaryTree tree_;
  BuildScratch scratch_;  ///< Kept for the next build (see BuildScratch).
  std::vector<Triangle> tris_;  ///< Triangle copies in leaf order (tris_[i] is prim_ids[i]).
  std::size_t triangles_ = 0;   ///< The scene's triangles at the last build or load (prim_ids may hold more: spatial splits).
  BuildQuality quality_ = BuildQuality::medium;  ///< The last build's (or load's): high, spatial splits.
  SlotCorners corners_;  ///< Refit's cache of the leaf slots' vertex indices, in sweep_order_.
  std::vector<std::uint32_t> sweep_order_;  ///< The slots in the order refit's sweep takes them (empty: to be made).
  struct SweepLeaf {
    std::uint32_t node;         ///< A leaf's node index,
    std::uint32_t first_entry;  ///< and its first triangle's place in sweep_order_.
  };
  std::vector<SweepLeaf> sweep_leaves_;  ///< The leaves in the sweep's order (with sweep_order_).
  BuildConfig config_;
};

}  // namespace atracer
