#include "atracer/accel/sbih/four_way_sah.h"

#include <algorithm>
#include <numeric>
#include <string>
#include <type_traits>

#include "atracer/accel/common/binning.h"
#include "atracer/accel/common/parallel_build.h"
#include "atracer/util/error.h"
#include "atracer/util/force_inline.h"

namespace atracer {
namespace {

struct Bin {
  BBox bounds;
  std::uint32_t count = 0;
};

/// Best single split of bins [b0, b1]: references in bins <= split go left.
/// Returns false when fewer than two bins hold references. cost = aL nL + aR nR.
bool best_split(const Bin* bins, unsigned b0, unsigned b1, unsigned& split, float& cost, float* right_area,
                std::uint32_t* right_count) {
  BBox acc;
  std::uint32_t cnt = 0;
  for (unsigned b = b1; b > b0; --b) {
    acc.extend(bins[b].bounds);
    cnt += bins[b].count;
    right_area[b] = acc.half_area();
    right_count[b] = cnt;
  }
  acc = BBox{};
  cnt = 0;
  bool found = false;
  cost = kInfinity;
  for (unsigned b = b0; b < b1; ++b) {
    acc.extend(bins[b].bounds);
    cnt += bins[b].count;
    if (cnt == 0 || right_count[b + 1] == 0) continue;
    const float c = acc.half_area() * static_cast<float>(cnt) + right_area[b + 1] * static_cast<float>(right_count[b + 1]);
    if (c < cost) { cost = c; split = b; found = true; }
  }
  return found;
}

float range_cost(const Bin* bins, unsigned b0, unsigned b1) {
  BBox acc;
  std::uint32_t cnt = 0;
  for (unsigned b = b0; b <= b1; ++b) { acc.extend(bins[b].bounds); cnt += bins[b].count; }
  return acc.half_area() * static_cast<float>(cnt);
}

/// A node to build. `region`: the space an interval node's child really
/// bounds, its parent's region clipped on the parent's axis to the child's
/// interval (the `interval` split's cost; the root's is its box).
struct Task {
  std::uint32_t node, begin, end, depth;
  BBox region;
  int parent_axis = -1;
};

/// A node's boxes: of its references' boxes and of their centroids.
struct Boxes {
  BBox bounds, cbounds;
  void merge(const Boxes& o) { bounds.extend(o.bounds); cbounds.extend(o.cbounds); }
};

/// SAH leaves: a node of at most this many references (one pack) is a leaf.
constexpr std::uint32_t kMinSahLeaf = kFourWayPack;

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

bool wide_rule(const BuildConfig& config) { return config.split == FourWaySplit::wide; }

/// Groups [g0, g1) (a power of two of them) over bins [b0, b1] by the
/// thesis's rule: the best SAH split, then the same for each side. Sets
/// last[g0 .. g1 - 2] and returns the cost; a range with no split is all in
/// its first group.
float thesis_groups(const Bin* bins, unsigned b0, unsigned b1, unsigned g0, unsigned g1, Scratch& s, unsigned* last) {
  if (g1 - g0 == 1) return range_cost(bins, b0, b1);
  unsigned sp = 0;
  float c = 0;
  if (!best_split(bins, b0, b1, sp, c, s.right_area.data(), s.right_count.data())) {
    for (unsigned g = g0; g + 1 < g1; ++g) last[g] = b1;
    return range_cost(bins, b0, b1);
  }
  const unsigned mid = (g0 + g1) / 2;
  last[mid - 1] = sp;
  if (g1 - g0 == 2) return c;
  return thesis_groups(bins, b0, sp, g0, mid, s, last) + thesis_groups(bins, sp + 1, b1, mid, g1, s, last);
}

/// The thesis's rule on one axis: the best SAH split, then the best split of
/// each side (and for a wider node, of each side's sides). False when fewer
/// than two bins hold references.
bool thesis_planes(const Bin* bins, unsigned nb, unsigned width, Scratch& s, float& cost, unsigned* last) {
  unsigned sp = 0;
  float c = 0;
  if (!best_split(bins, 0, nb - 1, sp, c, s.right_area.data(), s.right_count.data())) return false;
  const unsigned mid = width / 2;
  last[mid - 1] = sp;
  cost = thesis_groups(bins, 0, sp, 0, mid, s, last) + thesis_groups(bins, sp + 1, nb - 1, mid, width, s, last);
  return true;
}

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

bool optimal_planes(const Bin* bins, unsigned nb, unsigned width, int axis, const BBox* region, float visit, Scratch& s,
                    float& cost, unsigned* last, unsigned min_groups = 2) {
  s.used.clear();
  for (unsigned b = 0; b < nb; ++b)
    if (bins[b].count) s.used.push_back(b);
  const std::size_t m = s.used.size();
  if (m < min_groups) return false;
  s.range.assign(m * m, 0.0f);
  const RegionArea clipped_area(region ? *region : BBox{}, axis);
  for (std::size_t i = 0; i < m; ++i) {
    BBox acc;
    std::uint32_t cnt = 0;
    for (std::size_t j = i; j < m; ++j) {
      acc.extend(bins[s.used[j]].bounds);
      cnt += bins[s.used[j]].count;
      const float area = region ? clipped_area(acc.lo[axis], acc.hi[axis]) : acc.half_area();
      s.range[i * m + j] = area * (static_cast<float>(cnt) + visit);
    }
  }
  // best[g * m + j]: the cheapest cover of used bins 0..j by g + 1 groups.
  s.best.assign(width * m, kInfinity);
  s.arg.assign(width * m, 0);
  for (std::size_t j = 0; j < m; ++j) s.best[j] = s.range[j];
  for (std::size_t g = 1; g < width; ++g)
    for (std::size_t j = g; j < m; ++j)
      for (std::size_t i = g; i <= j; ++i) {
        const float c = s.best[(g - 1) * m + i - 1] + s.range[i * m + j];
        if (c < s.best[g * m + j]) { s.best[g * m + j] = c; s.arg[g * m + j] = static_cast<unsigned>(i); }
      }
  std::size_t groups = min_groups;  // at least two groups, or no progress
  for (std::size_t g = min_groups; g <= std::min<std::size_t>(width, m); ++g)
    if (s.best[(g - 1) * m + m - 1] < s.best[(groups - 1) * m + m - 1]) groups = g;
  cost = s.best[(groups - 1) * m + m - 1];
  // Walk back: group g ends at used bin `end`; empty groups go last.
  for (unsigned& l : std::span<unsigned>(last, width - 1)) l = nb - 1;
  std::size_t end = m - 1;
  for (std::size_t g = groups - 1; g > 0; --g) {
    const std::size_t start = s.arg[g * m + end];
    last[g - 1] = s.used[start - 1];
    end = start - 1;
  }
  return true;
}

/// The binning scale of each axis (0 for a flat axis, which is not binned).
Vec3 bin_scales(const Vec3& extent, unsigned nb) {
  Vec3 k;
  for (int a = 0; a < 3; ++a) k[a] = extent[a] > 0 ? static_cast<float>(nb) / extent[a] : 0.0f;
  return k;
}

/// Adds references ids[b, e) to the centroid bins of every axis that is not
/// flat: axis a's at a * nb, or, where second(r, a), at (3 + a) * nb (the
/// `wide` rule's wide references, the `binary` rule's second side).
/// Out of line: inlined into split_four, the subtree builds took 11% more
/// instructions (callgrind, sbih2 on hand).
template <class Second>
ATRACER_NOINLINE void add_to_bins(std::span<const PrimRef> refs, const std::uint32_t* ids, std::uint32_t b, std::uint32_t e,
                 const BBox& cbounds, const Vec3& k, unsigned nb, Second&& second, Bin* bins) {
  for (std::uint32_t i = b; i < e; ++i) {
    const PrimRef& r = refs[ids[i]];
    for (int a = 0; a < 3; ++a) {
      if (!(k[a] > 0)) continue;
      std::size_t at = static_cast<std::size_t>(a) * nb + bin_index(r.centroid[a], cbounds.lo[a], k[a], nb);
      at += second(r, a) ? 3 * static_cast<std::size_t>(nb) : 0;
      Bin& bin = bins[at];
      bin.bounds.extend(r.bounds);
      ++bin.count;
    }
  }
}

/// `count` bins of task t's references into `out`, filled by fill(b, e,
/// bins) over [t.begin, t.end); Big: in chunks on `threads` threads, merged
/// in chunk order (box unions and counts, so the same bins for any count).
template <bool Big, class Fill>
void bin_task(const Task& t, unsigned threads, std::size_t count, std::vector<Bin>& out, Fill&& fill) {
  if constexpr (Big) {
    out = reduce_build_chunks(
        t.begin, t.end, threads, std::vector<Bin>(count),
        [&](std::uint32_t b, std::uint32_t e) {
          std::vector<Bin> bins(count);
          fill(b, e, bins.data());
          return bins;
        },
        [](std::vector<Bin>& acc, const std::vector<Bin>& p) {
          for (std::size_t i = 0; i < acc.size(); ++i) {
            acc[i].bounds.extend(p[i].bounds);
            acc[i].count += p[i].count;
          }
        });
  } else {
    out.assign(count, Bin{});
    fill(t.begin, t.end, out.data());
  }
}

bool clipped_rule(FourWaySplit rule) {
  return rule == FourWaySplit::interval || rule == FourWaySplit::visit || rule == FourWaySplit::wide;
}

/// The best axis and its planes by the configured rule. `wide` also tries,
/// on each axis, the references wide on it as a group of their own beside
/// width - 1 groups of the others, and keeps whichever costs least (the
/// wide group priced like any other: the region over its interval, with the
/// visit cost).
Choice choose(Scratch& s, const BBox& cbounds, const Vec3& k, unsigned nb, unsigned width, const BuildConfig& config, const BBox& region,
              const Vec3& extent) {
  const FourWaySplit rule = config.split;
  const bool clipped = clipped_rule(rule);
  const float visit =
      rule == FourWaySplit::visit || rule == FourWaySplit::wide ? kFourWayVisitCost * config.cost_traversal / config.cost_intersect : 0.0f;
  Choice best;
  float best_cost = kInfinity;
  auto take = [&](int a, float cost, const unsigned* last, bool wide_group) {
    best_cost = cost;
    best = Choice{};
    best.axis = a;
    std::copy(last, last + (wide_group ? width - 2 : width - 1), best.last);
    best.lo = cbounds.lo[a];
    best.k = k[a];
    best.nb = nb;
    best.width = width;
    best.wide_group = wide_group;
    best.extent = extent[a];
    best.cost = cost;
  };
  for (int a = 0; a < 3; ++a) {
    if (!(k[a] > 0)) continue;
    const Bin* narrow = s.bins.data() + static_cast<std::size_t>(a) * nb;
    const Bin* wide_bins = narrow + 3 * static_cast<std::size_t>(nb);
    const Bin* bins = narrow;  // every reference's
    if (s.wide) {
      for (unsigned b = 0; b < nb; ++b) {
        s.merged[b] = narrow[b];
        s.merged[b].bounds.extend(wide_bins[b].bounds);
        s.merged[b].count += wide_bins[b].count;
      }
      bins = s.merged.data();
    }
    float cost = 0;
    unsigned last[kMaxIntervalWidth - 1];
    const bool ok = rule == FourWaySplit::thesis
                        ? thesis_planes(bins, nb, width, s, cost, last)
                        : optimal_planes(bins, nb, width, a, clipped ? &region : nullptr, visit, s, cost, last);
    if (ok && cost < best_cost) take(a, cost, last, false);
    if (s.wide) {
      Bin wide;
      std::uint32_t rest = 0;
      for (unsigned b = 0; b < nb; ++b) {
        wide.bounds.extend(wide_bins[b].bounds);
        wide.count += wide_bins[b].count;
        rest += narrow[b].count;
      }
      if (wide.count == 0 || rest == 0) continue;
      const float wide_cost = RegionArea(region, a)(wide.bounds.lo[a], wide.bounds.hi[a]) * (static_cast<float>(wide.count) + visit);
      if (!(wide_cost < best_cost) ||
          !optimal_planes(narrow, nb, width - 1, a, &region, visit, s, cost, last, 1) || !(cost + wide_cost < best_cost))
        continue;
      take(a, cost + wide_cost, last, true);
      // The wide group goes among the others by its interval's centre
      // (children are ordered along the axis; empty groups stay last).
      const float centre = wide.bounds.lo[a] + wide.bounds.hi[a];
      unsigned g = 0, pos = 0;
      BBox acc;
      for (unsigned b = 0; b < nb; ++b) {
        acc.extend(narrow[b].bounds);
        if (b == nb - 1 || (g + 1 < width - 1 && b == best.last[g])) {
          if (!acc.empty() && acc.lo[a] + acc.hi[a] < centre) ++pos;
          acc = BBox{};
          ++g;
        }
      }
      best.wide_pos = pos;
    }
  }
  return best;
}

/// The `binary` rule (see FourWaySplit::binary). `s.bins`: the node's, of all
/// three axes; side_bins(axis, plane, out) bins the references of either
/// side of `plane` on `axis` into `out` with the node's binning (6 x nb:
/// the first side's axis a at a * nb, the second's at (3 + a) * nb). A side's best split on the first axis is a plane; on another
/// axis, or none, the side is one child (the next level splits it there).
template <class SideBins>
Choice choose_binary(Scratch& s, const BBox& cbounds, const Vec3& k, unsigned nb, unsigned width, SideBins&& side_bins) {
  Choice best;
  float best_cost = kInfinity;
  unsigned best_sp = 0;
  for (int a = 0; a < 3; ++a) {
    if (!(k[a] > 0)) continue;
    unsigned sp = 0;
    float cost = 0;
    if (best_split(s.bins.data() + static_cast<std::size_t>(a) * nb, 0, nb - 1, sp, cost, s.right_area.data(), s.right_count.data()) &&
        cost < best_cost) {
      best_cost = cost;
      best.axis = a;
      best_sp = sp;
    }
  }
  if (best.axis < 0) return best;
  const int axis = best.axis;
  best.lo = cbounds.lo[axis];
  best.k = k[axis];
  best.nb = nb;
  best.width = width;
  const std::vector<Bin>& sides = s.merged;
  side_bins(axis, best_sp, s.merged);
  const Bin* node_bins = s.bins.data() + static_cast<std::size_t>(axis) * nb;
  const unsigned mid = width / 2;
  best.last[mid - 1] = best_sp;
  best.cost = 0;
  for (unsigned side = 0; side < 2; ++side) {
    const unsigned b0 = side == 0 ? 0 : best_sp + 1, b1 = side == 0 ? best_sp : nb - 1;
    const unsigned g0 = side == 0 ? 0 : mid, g1 = side == 0 ? mid : width;
    // The side's best split over all axes.
    int side_axis = -1;
    float side_cost = kInfinity;
    for (int a = 0; a < 3; ++a) {
      if (!(k[a] > 0)) continue;
      unsigned sp = 0;
      float cost = 0;
      const Bin* bins = sides.data() + (static_cast<std::size_t>(side) * 3 + static_cast<std::size_t>(a)) * nb;
      if (best_split(bins, 0, nb - 1, sp, cost, s.right_area.data(), s.right_count.data()) && cost < side_cost) {
        side_cost = cost;
        side_axis = a;
      }
    }
    if (side_axis == axis) {
      best.cost += thesis_groups(node_bins, b0, b1, g0, g1, s, best.last);
    } else {
      for (unsigned g = g0; g + 1 < g1; ++g) best.last[g] = b1;
      best.cost += range_cost(node_bins, b0, b1);
    }
  }
  return best;
}

/// Coincident centroids or too deep: groups [g0, g1) (cut[g0] and cut[g1]
/// set) by halving at the object median of `axis`, recursively.
void median_groups(std::span<const PrimRef> refs, std::uint32_t* ids, int axis, unsigned g0, unsigned g1, std::uint32_t* cut) {
  if (g1 - g0 < 2) return;
  auto less = [&](std::uint32_t x, std::uint32_t y) { return refs[x].centroid[axis] < refs[y].centroid[axis]; };
  const unsigned mid = (g0 + g1) / 2;
  cut[mid] = cut[g0] + (cut[g1] - cut[g0]) / 2;
  std::nth_element(ids + cut[g0], ids + cut[mid], ids + cut[g1], less);
  median_groups(refs, ids, axis, g0, mid, cut);
  median_groups(refs, ids, axis, mid, g1, cut);
}

/// Groups [g0, g1) of the references [cut[g0], cut[g1]) by `c`, recursively
/// halving with std::partition.
void partition_groups(std::span<const PrimRef> refs, std::uint32_t* ids, const Choice& c, unsigned g0, unsigned g1, std::uint32_t* cut) {
  if (g1 - g0 < 2) return;
  const unsigned mid = (g0 + g1) / 2, bound = c.last[mid - 1];
  auto left = [&](std::uint32_t id) { return c.wide_group ? c.group(refs[id]) < mid : c.bin(refs[id]) <= bound; };
  cut[mid] = static_cast<std::uint32_t>(std::partition(ids + cut[g0], ids + cut[g1], left) - ids);
  partition_groups(refs, ids, c, g0, mid, cut);
  partition_groups(refs, ids, c, mid, g1, cut);
}

/// The stable partition of phase 1 for a width known at run time.
void partition_big(std::span<const PrimRef> refs, std::uint32_t* ids, const Task& t, const Choice& c, std::uint32_t* tmp,
                   unsigned threads, std::uint32_t* cut) {
  auto group = [&](std::uint32_t id) { return c.group(refs[id]); };
  auto run = [&](auto k) {
    const auto cuts = stable_partition_chunks<decltype(k)::value>(ids, t.begin, t.end, tmp, threads, group);
    std::copy(cuts.begin(), cuts.end(), cut);
  };
  switch (c.width) {
    case 4: run(std::integral_constant<unsigned, 4>{}); break;
    case 8: run(std::integral_constant<unsigned, 8>{}); break;
    default: run(std::integral_constant<unsigned, 16>{}); break;
  }
}

/// A node's bounds and, for an inner node, its axis and `width` groups
/// [cut[g], cut[g + 1]) (numbered by place_four).
struct FourSplit {
  BBox bounds;
  BBox region;  ///< The task's region (see Task), which its children's are clipped from.
  bool leaf = false;
  int axis = -1;
  std::uint32_t cut[kMaxIntervalWidth + 1] = {};
};

/// The bounds of task t's references and, when t has more than max_leaf,
/// its split. Big (phase 1 of parallel_build.h): every pass in chunks on
/// `threads` threads, bins merged in chunk order and a stable partition
/// through `tmp` (room for t's references); else std::partition on this
/// thread with the bins of `scratch`.
template <bool Big>
FourSplit split_four(std::span<const PrimRef> refs, std::uint32_t* ids, const Task& t, const BuildConfig& config,
                     unsigned width, Scratch& scratch, unsigned threads, std::uint32_t* tmp) {
  const unsigned nb = config.bins;
  auto boxes = [&](std::uint32_t b, std::uint32_t e) {
    Boxes r;
    for (std::uint32_t i = b; i < e; ++i) {
      r.bounds.extend(refs[ids[i]].bounds);
      r.cbounds.extend(refs[ids[i]].centroid);
    }
    return r;
  };
  Boxes box;
  if constexpr (Big) box = reduce_build_chunks(t.begin, t.end, threads, Boxes{}, boxes, [](Boxes& a, const Boxes& p) { a.merge(p); });
  else box = boxes(t.begin, t.end);
  FourSplit out;
  out.bounds = box.bounds;
  // The region: the root's box, else the parent's region clipped on the
  // parent's axis to this node's interval.
  out.region = t.parent_axis < 0 ? box.bounds : t.region;
  if (t.parent_axis >= 0) {
    const int pa = t.parent_axis;
    out.region.lo[pa] = std::max(out.region.lo[pa], box.bounds.lo[pa]);
    out.region.hi[pa] = std::min(out.region.hi[pa], box.bounds.hi[pa]);
  }
  // A node of at most max_leaf references is a leaf, or with SAH leaves
  // (K_T, K_I) one unless a split costs less than testing them all.
  const std::uint32_t count = t.end - t.begin;
  const bool may_leaf = count <= config.max_leaf;
  if (may_leaf && (!config.sah_leaves || count <= kMinSahLeaf || t.depth >= kFourWaySahDepthLimit)) {
    out.leaf = true;
    return out;
  }
  const Vec3 extent = box.cbounds.extent();
  const Vec3 box_extent = box.bounds.extent();
  const std::size_t bin_count = Scratch::bins_for(nb, scratch.wide);
  Choice c;
  if (t.depth < kFourWaySahDepthLimit) {
    const Vec3 k = bin_scales(extent, nb);
    bin_task<Big>(t, threads, bin_count, scratch.bins, [&](std::uint32_t b, std::uint32_t e, Bin* bins) {
      if (scratch.wide)
        add_to_bins(refs, ids, b, e, box.cbounds, k, nb, [&](const PrimRef& r, int a) { return is_wide(r, a, box_extent[a]); }, bins);
      else
        add_to_bins(refs, ids, b, e, box.cbounds, k, nb, [](const PrimRef&, int) { return false; }, bins);
    });
    if (config.split == FourWaySplit::binary) {
      auto side_bins = [&](int axis, unsigned plane, std::vector<Bin>& out_bins) {
        auto second_side = [&](const PrimRef& r, int) { return bin_index(r.centroid[axis], box.cbounds.lo[axis], k[axis], nb) > plane; };
        bin_task<Big>(t, threads, 6 * static_cast<std::size_t>(nb), out_bins, [&](std::uint32_t b, std::uint32_t e, Bin* bins) {
          add_to_bins(refs, ids, b, e, box.cbounds, k, nb, second_side, bins);
        });
      };
      c = choose_binary(scratch, box.cbounds, k, nb, width, side_bins);
    } else {
      c = choose(scratch, box.cbounds, k, nb, width, config, out.region, box_extent);
    }
  }
  if (may_leaf) {
    // Both costs on the box the rule prices the groups in.
    const bool clipped = clipped_rule(config.split);
    const float area = (clipped ? out.region : out.bounds).half_area();
    if (c.axis < 0 || config.cost_intersect * static_cast<float>(count) * area <=
                          config.cost_traversal * area + config.cost_intersect * c.cost) {
      out.leaf = true;
      return out;
    }
  }
  std::uint32_t* cut = out.cut;
  out.axis = c.axis;
  cut[0] = t.begin;
  cut[width] = t.end;
  if (c.axis < 0) {
    out.axis = max_axis(extent);
    median_groups(refs, ids, out.axis, 0, width, cut);
  } else if constexpr (Big) {
    partition_big(refs, ids, t, c, tmp, threads, cut);
  } else {
    partition_groups(refs, ids, c, 0, width, cut);
  }
  return out;
}

/// Writes t's node: a leaf, or an inner node whose `width` children are the
/// next nodes of `nodes`; calls child(task) for children 0 to width - 1.
template <class Child>
void place_four(std::vector<FourWayNode>& nodes, const Task& t, const FourSplit& split, unsigned width, std::size_t& leaves,
                Child&& child) {
  FourWayNode& node = nodes[t.node];
  node.bounds = split.bounds;
  if (split.leaf) {
    node.first = t.begin;
    node.count = t.end - t.begin;
    node.axis = -1;
    ++leaves;
    return;
  }
  const auto first_child = static_cast<std::uint32_t>(nodes.size());
  nodes[t.node].child = first_child;
  nodes[t.node].axis = split.axis;
  nodes[t.node].count = 0;
  for (unsigned g = 0; g < width; ++g) nodes.emplace_back();
  for (unsigned g = 0; g < width; ++g) {
    ATRACER_CHECK(split.cut[g + 1] - split.cut[g] < t.end - t.begin, "interval split made no progress");
    child(Task{first_child + static_cast<std::uint32_t>(g), split.cut[g], split.cut[g + 1], t.depth + 1, split.region, split.axis});
  }
}

/// Builds the subtree of `root` (node 0 of `nodes`, which it fills) on one thread.
void build_subtree(std::span<const PrimRef> refs, std::uint32_t* ids, Task root, const BuildConfig& config, unsigned width,
                   std::vector<FourWayNode>& nodes, unsigned& depth, std::size_t& leaves) {
  Scratch scratch(config.bins, wide_rule(config));
  std::vector<Task> stack;
  stack.reserve(width * kFourWayMaxDepth);
  nodes.assign(1, FourWayNode{});
  root.node = 0;
  stack.push_back(root);
  while (!stack.empty()) {
    const Task t = stack.back();
    stack.pop_back();
    depth = std::max(depth, t.depth);
    const FourSplit split = split_four<false>(refs, ids, t, config, width, scratch, 1, nullptr);
    const std::size_t top = stack.size();
    place_four(nodes, t, split, width, leaves, [&](const Task& c) { stack.push_back(c); });
    std::reverse(stack.begin() + static_cast<std::ptrdiff_t>(top), stack.end());  // child 0 on top
  }
}

}  // namespace

void build_four_way_sah(std::span<const PrimRef> refs, const BuildConfig& config, FourWayTree& out, unsigned width) {
  config.validate();
  if (width != 4 && width != 8 && width != 16) throw Error("an interval hierarchy is 4, 8 or 16 wide, not " + std::to_string(width));
  out.width = width;
  const std::size_t n = refs.size();
  ATRACER_CHECK(n < 0x7fffffffu, "too many primitives for 32-bit references");
  out.nodes.clear();
  out.prim_ids.resize(n);
  std::iota(out.prim_ids.begin(), out.prim_ids.end(), 0u);
  out.depth = 0;
  out.leaves = 0;
  if (n == 0) return;
  out.nodes.reserve(width * (n / std::max(1u, config.max_leaf) + 1) + 1);
  const unsigned nb = config.bins, threads = std::max(1u, config.threads);
  std::uint32_t* ids = out.prim_ids.data();
  const std::uint32_t big = std::max(kSubtreeRefs, config.max_leaf);

  // Phase 1 (parallel_build.h): the big nodes, a level at a time; the small
  // ones are listed as subtrees.
  std::vector<Task> subtrees;
  std::vector<std::uint32_t> tmp(n > big ? n : 0);
  out.nodes.emplace_back();
  split_big_tasks(
      Task{0, 0, static_cast<std::uint32_t>(n), 1, BBox{}, -1}, [&](const Task& t) { return t.end - t.begin > big; },
      [](const Task& t) { return t.end - t.begin; }, threads, subtrees,
      [&](const Task& t, unsigned th) {
        Scratch scratch(nb, wide_rule(config));
        return split_four<true>(refs, ids, t, config, width, scratch, th, tmp.data() + t.begin);
      },
      [&](const Task& t, const FourSplit& split, std::vector<Task>& next) {
        out.depth = std::max(out.depth, t.depth);
        place_four(out.nodes, t, split, width, out.leaves, [&](const Task& c) { next.push_back(c); });
      });

  // Phase 2: each subtree on one thread into nodes of its own, then appended
  // in list order (its root takes the slot its parent reserved).
  std::vector<BuiltSubtree<FourWayNode>> built(subtrees.size());
  build_subtrees(subtrees.size(), threads, [&](std::size_t i) { return subtrees[i].end - subtrees[i].begin; }, [&](std::size_t i) {
    build_subtree(refs, ids, subtrees[i], config, width, built[i].nodes, built[i].depth, built[i].leaves);
  });
  for (std::size_t i = 0; i < subtrees.size(); ++i) {
    append_subtree(out.nodes, subtrees[i].node, built[i].nodes, [](FourWayNode node, std::uint32_t base) {
      if (!node.is_leaf()) node.child += base;
      return node;
    });
    out.depth = std::max(out.depth, built[i].depth);
    out.leaves += built[i].leaves;
  }
}

}  // namespace atracer
