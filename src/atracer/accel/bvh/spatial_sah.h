#pragma once
/// \file The split BVH of Stich, Friedrich and Dietrich 2009 ("Spatial
/// splits in bounding volume hierarchies"), `--quality high`: binned SAH over
/// object splits (as build_binned_sah) and over spatial splits, where a
/// node's box is cut into bins along an axis and each triangle's part in a
/// bin is clipped to it. A spatial split is looked for only where the best
/// object split's two children overlap by more than kSpatialAlpha of the
/// root's surface area (their overlap test), and taken only while the
/// references it adds stay within kSpatialBudget of the triangle count. A
/// triangle a cut crosses goes to both sides, each with the box of its part
/// there, so out.prim_ids may hold a triangle more than once.
///
/// It needs the triangles themselves, not only their boxes (the one builder
/// that does: clipping is what spatial splits are). The nodes are tasks of
/// BuildTasks, the top ones binned on every thread; the tree is the same for
/// any thread count.
#include <span>

#include "atracer/accel/bvh/binned_sah.h"
#include "atracer/core/triangle.h"

namespace atracer {

/// The overlap, over the root's half area, above which a node tries spatial splits (Stich et al.'s alpha).
/// Theirs is 1e-5; 1e-4 built Sponza and the kitchen 1.25-1.5x faster with the same rays (docs/results/quality-high.md).
inline constexpr float kSpatialAlpha = 1e-4f;
/// At most this fraction of the triangle count in added references.
inline constexpr float kSpatialBudget = 0.3f;
/// The most references a split BVH over n triangles holds (n and the budget).
inline std::size_t spatial_reference_limit(std::size_t n) {
  return n + static_cast<std::size_t>(kSpatialBudget * static_cast<float>(n));
}
/// Spatial bins per axis.
inline constexpr unsigned kSpatialBins = 32;

/// Builds `out` over `triangles` (id order) as build_binned_sah does
/// (config.bins object bins, config.max_leaf, `leaf`), with spatial splits.
void build_spatial_sah(std::span<const Triangle> triangles, const BuildConfig& config, BinaryTree& out, LeafRule leaf = {});

/// The boxes of `t`'s parts on either side of the plane at `pos` on
/// `axis`, each within `box` and on its side of the plane (empty where none):
/// the box of the triangle cut by the plane, grown by a few ulps for the
/// rounded crossings, clipped to `box` (Embree's splitPrimitive). Each
/// holds every point of the triangle inside `box` on its side.
void split_bounds(const Triangle& t, const BBox& box, int axis, float pos, BBox& left, BBox& right);

}  // namespace atracer
