#pragma once
/// \file The plane rules of the interval hierarchies' build (four_way_sah.cpp),
/// apart from the bins, the partition and the driver: given a node's
/// centroid bins on each axis, where its width - 1 planes go on one axis,
/// by the rule of `--split` (FourWaySplit): the thesis's (the best SAH
/// split, then of each side), the dynamic programme (`sah`, `interval`,
/// `visit`, `wide`) and `binary`. Internal to the library; tests call the
/// rules on hand-made bins (tests/four_way_planes_test.cpp).
#include <algorithm>
#include <cstdint>
#include <functional>
#include <vector>

#include "atracer/accel/common/binning.h"
#include "atracer/accel/config.h"
#include "atracer/accel/sbih/four_way_sah.h"
#include "atracer/core/bbox.h"
#include "atracer/core/prim_ref.h"

namespace atracer::four_way {

struct Bin {
  BBox bounds;
  std::uint32_t count = 0;
};

/// Best single split of bins [b0, b1]: references in bins <= split go left.
/// Returns false when fewer than two bins hold references. cost = aL nL + aR nR.
/// right_area, right_count: room for b1 + 1 entries.
bool best_split(const Bin* bins, unsigned b0, unsigned b1, unsigned& split, float& cost, float* right_area,
                std::uint32_t* right_count);

/// The SAH cost of one group of bins [b0, b1]: its box's half area x count.
float range_cost(const Bin* bins, unsigned b0, unsigned b1);

/// The `wide` rule: a reference whose extent on an axis is over
/// kWideFraction of the node box's there is wide on it. E / 2 by measurement
/// (docs/results/split.md, fifth pass: E / 8 and E / 4 test more triangles on
/// kitchen and sponza, 0.6 and 0.75 more on all three interiors).
constexpr float kWideFraction = 0.5f;
inline bool is_wide(const PrimRef& r, int axis, float extent) {
  return r.bounds.hi[axis] - r.bounds.lo[axis] > kWideFraction * extent;
}

/// The width - 1 planes of a node and how they sort a reference: group g
/// takes the bins up to last[g] (group width - 1 the rest); a group whose
/// last bin is its predecessor's is empty.
/// With a wide group (the `wide` rule), the references wide on `axis` form
/// group wide_pos and the others the width - 1 groups of the planes,
/// numbered around it.
struct Choice {
  int axis = -1;  ///< -1: no SAH split (object-median groups instead).
  unsigned last[kMaxIntervalWidth - 1] = {};
  float lo = 0, k = 0;  ///< The binning of `axis`.
  unsigned nb = 0;
  unsigned width = 4;
  bool wide_group = false;
  unsigned wide_pos = 0;
  float extent = 0;  ///< The node box's extent on `axis` (is_wide).
  float cost = kInfinity;  ///< The rule's sum over groups of area x count.
  unsigned group_of_bin(unsigned b) const {
    unsigned g = 0;
    const unsigned planes_groups = wide_group ? width - 1 : width;
    while (g + 1 < planes_groups && b > last[g]) ++g;
    return g;
  }
  unsigned bin(const PrimRef& r) const { return bin_index(r.centroid[axis], lo, k, nb); }
  unsigned group(const PrimRef& r) const {
    if (!wide_group) return group_of_bin(bin(r));
    if (is_wide(r, axis, extent)) return wide_pos;
    const unsigned g = group_of_bin(bin(r));
    return g >= wide_pos ? g + 1 : g;
  }
};

/// Per-node working memory: bins of all three axes (axis a's at a * nb;
/// for `wide`, of the references not wide on a, and the wide ones' at
/// (3 + a) * nb), and the dynamic programme's tables.
struct Scratch {
  bool wide;
  std::vector<Bin> bins;
  std::vector<Bin> merged;           ///< `wide`: one axis's bins of all references; `binary`: the two sides' bins.
  std::vector<float> right_area;
  std::vector<std::uint32_t> right_count;
  std::vector<unsigned> used;        ///< The non-empty bins of an axis.
  std::vector<float> range, best;    ///< Cost of each range of used bins; best cover of each prefix per group count.
  std::vector<unsigned> arg;         ///< Where the best cover's last group starts.
  Scratch(unsigned nb, bool wide_)
      : wide(wide_), bins(bins_for(nb, wide_)), merged(nb), right_area(nb), right_count(nb) {}
  static std::size_t bins_for(unsigned nb, bool wide) { return (wide ? 6 : 3) * static_cast<std::size_t>(nb); }
};

inline bool wide_rule(const BuildConfig& config) { return config.split == FourWaySplit::wide; }

/// Groups [g0, g1) (a power of two of them) over bins [b0, b1] by the
/// thesis's rule: the best SAH split, then the same for each side. Sets
/// last[g0 .. g1 - 2] and returns the cost; a range with no split is all in
/// its first group.
float thesis_groups(const Bin* bins, unsigned b0, unsigned b1, unsigned g0, unsigned g1, Scratch& s, unsigned* last);

/// The thesis's rule on one axis: the best SAH split, then the best split of
/// each side (and for a wider node, of each side's sides). False when fewer
/// than two bins hold references.
bool thesis_planes(const Bin* bins, unsigned nb, unsigned width, Scratch& s, float& cost, unsigned* last);

/// The half area of `region` clipped on `axis` to [lo, hi].
struct RegionArea {
  float rlo, rhi, perimeter, cross;
  RegionArea(const BBox& region, int axis) : rlo(region.lo[axis]), rhi(region.hi[axis]) {
    const int a1 = (axis + 1) % 3, a2 = (axis + 2) % 3;
    const float e1 = region.hi[a1] - region.lo[a1], e2 = region.hi[a2] - region.lo[a2];
    perimeter = e1 + e2;
    cross = e1 * e2;
  }
  float operator()(float lo, float hi) const { return std::max(std::min(hi, rhi) - std::max(lo, rlo), 0.0f) * perimeter + cross; }
};

/// The best width - 1 planes on one axis by dynamic programming over the
/// non-empty bins (Bellman's segmentation: the cheapest cover of bins 0..j
/// by g + 1 contiguous groups is the cheapest cover of 0..i-1 by g groups
/// plus group i..j), minimizing the sum over groups of count x cost(group).
/// cost: the half area of the group's box, or with `region` (the `interval`
/// and `visit` rules) the half area of the region clipped on `axis` to the
/// group's interval, which is what an interval node's child bounds; `visit`
/// (the `visit` rule's child cost) is added to every group's count. O(m^2) per axis
/// for m non-empty bins and width groups. False when fewer than two bins hold references.
/// min_groups: 2, or 1 beside a wide group, which makes progress on its own.
bool optimal_planes(const Bin* bins, unsigned nb, unsigned width, int axis, const BBox* region, float visit, Scratch& s,
                    float& cost, unsigned* last, unsigned min_groups = 2);

/// The rules that price a group by the region it bounds (`interval`, `visit`, `wide`).
bool clipped_rule(FourWaySplit rule);

/// The best axis and its planes by the configured rule. `wide` also tries,
/// on each axis, the references wide on it as a group of their own beside
/// width - 1 groups of the others, and keeps whichever costs least (the
/// wide group priced like any other: the region over its interval, with the
/// visit cost).
Choice choose(Scratch& s, const BBox& cbounds, const Vec3& k, unsigned nb, unsigned width, const BuildConfig& config, const BBox& region,
              const Vec3& extent);

/// side_bins(axis, plane, out): see choose_binary.
using SideBins = std::function<void(int axis, unsigned plane, std::vector<Bin>& out)>;

/// The `binary` rule (see FourWaySplit::binary). `s.bins`: the node's, of all
/// three axes; side_bins(axis, plane, out) bins the references of either
/// side of `plane` on `axis` into `out` with the node's binning (6 x nb:
/// the first side's axis a at a * nb, the second's at (3 + a) * nb). A side's best split on the first axis is a plane; on another
/// axis, or none, the side is one child (the next level splits it there).
Choice choose_binary(Scratch& s, const BBox& cbounds, const Vec3& k, unsigned nb, unsigned width, const SideBins& side_bins);

}  // namespace atracer::four_way
