#include "atracer/accel/sbih/four_way_planes.h"

#include <algorithm>
#include <span>

namespace atracer::four_way {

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

bool optimal_planes(const Bin* bins, unsigned nb, unsigned width, int axis, const BBox* region, float visit, Scratch& s,
                    float& cost, unsigned* last, unsigned min_groups) {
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
Choice choose_binary(Scratch& s, const BBox& cbounds, const Vec3& k, unsigned nb, unsigned width, const SideBins& side_bins) {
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

}  // namespace atracer::four_way
