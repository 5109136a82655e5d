#pragma once
/// \file Build settings and memory figures of a structure: part of the public
/// API (<atracer/atracer.h>), so standard headers only.
#include <cstddef>
#include <string_view>

namespace atracer {

/// How the 4-way builder of SBIH and SBIH2 places a node's three planes (`--split`).
enum class FourWaySplit : unsigned char {
  /// The thesis's rule (section 2.2.2): the best binned-SAH split, then the
  /// best split of each side, every cost on the children's boxes.
  thesis,
  /// The best three planes of the same cost (children's boxes), by dynamic
  /// programming over the bins.
  optimal,
  /// The best three planes by what an interval node's children really
  /// bound: the node's region clipped on the axis to each child's interval
  /// (not the child's box), by the same dynamic programming.
  interval,
  /// `interval` plus the cost of visiting each child: every group adds
  /// kFourWayVisitCost x K_T / K_I triangle tests over its region, so the
  /// rule no longer cuts a node into many thin slabs on one axis where the
  /// next level would split better on another (the SAH's K_T term, which
  /// the three rules above leave out).
  visit,
  /// `visit`, and on each axis also a group of their own for the references
  /// wide on it (extent over half the node box's) beside width - 1 groups of
  /// the rest, when that costs less: a floor or a wall no longer widens the
  /// interval of a group of small triangles.
  wide,
  /// The planes of a binary SAH tree's top two levels: the best binned-SAH
  /// split over all axes, then each side's best split over all axes, taken
  /// as a plane only where it lies on the first split's axis (else that side
  /// is one child); costs on the children's boxes. (sbih2x8/x16: below the
  /// second level, each side's planes by the thesis's rule on that axis.)
  binary,
};

/// Triangle tests that one child visit of an interval node costs in the
/// `visit` rule (with K_T = K_I = 1), by measurement (docs/results/split.md:
/// 16 or 32 about equal; 4 and 128 slower).
inline constexpr float kFourWayVisitCost = 16.0f;

/// `--split` names: thesis, optimal, interval, visit, wide, binary. False for any other.
bool parse_four_way_split(std::string_view name, FourWaySplit& out);
/// The rule's name, as parse_four_way_split takes it.
const char* four_way_split_name(FourWaySplit rule);
/// "thesis, optimal, interval, visit, wide or binary", for usage errors.
inline constexpr const char* kFourWaySplitNames = "thesis, optimal, interval, visit, wide or binary";

/// What a leaf keeps of its triangles (`--leaf-layout`).
enum class LeafLayout : unsigned char {
  /// Copies in SIMD packs (36 bytes a triangle, plus its 4-byte id): the
  /// leaf test loads them directly.
  copy,
  /// Only the ids, into the frame's vertex and index arrays (4 bytes a
  /// triangle): the leaf test gathers each pack from the scene, and refit
  /// writes no triangle data (from its first call it keeps each slot's
  /// vertex indices, 12 bytes, as working memory that memory() does not
  /// count, like every layout's refit). The interval structures (bih, kdtree,
  /// sbih, sbih2, sbih2x8, sbih2x16) honour it; the BVHs keep copies.
  index,
};

/// `--leaf-layout` names: copy, index. False for any other.
bool parse_leaf_layout(std::string_view name, LeafLayout& out);

/// How hard a BVH builder works for the tree (`--quality`).
enum class BuildQuality : unsigned char {
  /// Binned SAH over object splits (Embree's medium quality): fast enough to
  /// rebuild every frame.
  medium,
  /// The split BVH (Stich, Friedrich and Dietrich 2009): object and spatial
  /// splits, a triangle that a cut crosses in the leaves on both sides. For
  /// static meshes: slower to build, faster to trace where triangles are
  /// large (Sponza). bvh, bvh8 and sbvh honour it; the other structures
  /// build as medium.
  high,
  /// The default: high for what is built once for a whole animation (a
  /// two-level scene's static meshes, which its rigid instances use),
  /// medium for everything built again or refitted each frame (a soup, a
  /// deforming mesh). A structure given it on its own builds as medium.
  automatic,
};

/// `--quality` names: medium, high, auto. False for any other.
bool parse_build_quality(std::string_view name, BuildQuality& out);
/// "medium", "high" or "auto".
const char* build_quality_name(BuildQuality quality);
/// The quality a build of something built once (`built_once`: a static
/// mesh) or rebuilt every frame takes for `asked`: automatic resolved, the
/// others as they are.
inline BuildQuality resolve_quality(BuildQuality asked, bool built_once) {
  if (asked != BuildQuality::automatic) return asked;
  return built_once ? BuildQuality::high : BuildQuality::medium;
}

/// The most threads a build or a batch query may ask for (the command line's
/// -th cap): BuildConfig::validate and Structure's batch calls refuse more.
inline constexpr unsigned kMaxThreads = 1024;

/// Build parameters (thesis appendix A: -bn, -mlt). Every builder respects
/// bins and max_leaf; the costs are the SAH's K_T and K_I.
struct BuildConfig {
  unsigned bins = 8;              ///< Binned-SAH bins per axis (`bn`).
  unsigned max_leaf = 16;         ///< A node with at most this many triangles becomes a leaf (`mlt`).
  float cost_traversal = 1.0f;    ///< K_T: cost of visiting a node.
  float cost_intersect = 1.0f;    ///< K_I: cost of one triangle test.
  unsigned threads = 1;           ///< Build threads, 1 to kMaxThreads (every builder uses them; the tree does not depend on their number).
  /// SBIH/SBIH2's plane rule (`--split`). `wide` by measurement
  /// (docs/results/split.md: fifth pass, sbih2 visits 24-44% fewer nodes
  /// per ray than with `visit` on toasters, kitchen and sponza and builds
  /// the same trees on the single objects; third pass, `visit` up to 1.6x
  /// faster than `interval`, which was 1.18-1.5x faster than `thesis`);
  /// `thesis` reproduces the thesis's tables.
  FourWaySplit split = FourWaySplit::wide;
  /// SBIH/SBIH2: nodes of at most max_leaf references split on when the 4-way
  /// SAH finds a split cheaper than a leaf (K_T, K_I), as the BVH builders do;
  /// false: every such node is a leaf (the thesis).
  bool sah_leaves = false;
  /// Triangle copies or ids in the leaves (`--leaf-layout`); with `index`
  /// the structure reads the SceneView it was last built, refitted or
  /// loaded with, which must stay valid while it traces.
  LeafLayout leaf_layout = LeafLayout::copy;
  /// Trace with the watertight triangle test (Woop, Benthin and Wald 2013)
  /// and box tests widened to match (`--watertight`); Moeller-Trumbore otherwise.
  bool watertight = false;
  /// Object splits only, or spatial splits too (`--quality`; see BuildQuality::automatic).
  BuildQuality quality = BuildQuality::automatic;
  /// Throws Error when a value is out of range (bins < 2, max_leaf < 1, costs
  /// <= 0, threads not in [1, kMaxThreads]) or an enum is none of its values.
  void validate() const;
};

/// Bytes a structure holds, counted separately as the thesis's table 3.4 asks.
struct MemoryStats {
  std::size_t node_bytes = 0;      ///< Inner and leaf nodes.
  std::size_t ref_bytes = 0;       ///< Triangle references (indices).
  std::size_t triangle_bytes = 0;  ///< Triangle copies kept for traversal.
  std::size_t total() const { return node_bytes + ref_bytes + triangle_bytes; }
};

}  // namespace atracer
