#include "atracer/accel/sbih/four_way_sah.h"

#include <algorithm>
#include <numeric>

#include "atracer/accel/common/binning.h"
#include "atracer/util/error.h"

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

}  // namespace

void build_four_way_sah(std::span<const PrimRef> refs, const BuildConfig& config, FourWayTree& out) {
  config.validate();
  const std::size_t n = refs.size();
  ATRACER_CHECK(n < 0x7fffffffu, "too many primitives for 32-bit references");
  out.nodes.clear();
  out.prim_ids.resize(n);
  std::iota(out.prim_ids.begin(), out.prim_ids.end(), 0u);
  out.depth = 0;
  out.leaves = 0;
  if (n == 0) return;
  out.nodes.reserve(4 * (n / std::max(1u, config.max_leaf) + 1) + 1);
  const unsigned nb = config.bins;
  std::vector<Bin> bins(nb);
  std::vector<float> right_area(nb);
  std::vector<std::uint32_t> right_count(nb);
  std::uint32_t* ids = out.prim_ids.data();

  struct Task { std::uint32_t node, begin, end, depth; };
  std::vector<Task> stack;
  stack.reserve(4 * kFourWayMaxDepth);
  out.nodes.emplace_back();
  stack.push_back({0, 0, static_cast<std::uint32_t>(n), 1});
  while (!stack.empty()) {
    const Task t = stack.back();
    stack.pop_back();
    out.depth = std::max(out.depth, t.depth);
    BBox bounds, cbounds;
    for (std::uint32_t i = t.begin; i < t.end; ++i) {
      bounds.extend(refs[ids[i]].bounds);
      cbounds.extend(refs[ids[i]].centroid);
    }
    out.nodes[t.node].bounds = bounds;
    const std::uint32_t count = t.end - t.begin;
    if (count <= config.max_leaf) {
      out.nodes[t.node].first = t.begin;
      out.nodes[t.node].count = count;
      out.nodes[t.node].axis = -1;
      ++out.leaves;
      continue;
    }
    // The best axis: three SAH sweeps on that axis (split, then each side).
    int best_axis = -1;
    unsigned best_s = 0, best_s1 = 0, best_s2 = 0;
    bool best_has1 = false, best_has2 = false;
    float best_cost = kInfinity;
    const Vec3 extent = cbounds.extent();
    for (int a = 0; a < 3 && t.depth < kFourWaySahDepthLimit; ++a) {
      if (!(extent[a] > 0)) continue;
      const float k = static_cast<float>(nb) / extent[a];
      std::fill(bins.begin(), bins.end(), Bin{});
      for (std::uint32_t i = t.begin; i < t.end; ++i) {
        const PrimRef& r = refs[ids[i]];
        Bin& b = bins[bin_index(r.centroid[a], cbounds.lo[a], k, nb)];
        b.bounds.extend(r.bounds);
        ++b.count;
      }
      unsigned s = 0, s1 = 0, s2 = 0;
      float c = 0, c1 = 0, c2 = 0;
      if (!best_split(bins.data(), 0, nb - 1, s, c, right_area.data(), right_count.data())) continue;
      const bool has1 = best_split(bins.data(), 0, s, s1, c1, right_area.data(), right_count.data());
      const bool has2 = best_split(bins.data(), s + 1, nb - 1, s2, c2, right_area.data(), right_count.data());
      const float cost = (has1 ? c1 : range_cost(bins.data(), 0, s)) + (has2 ? c2 : range_cost(bins.data(), s + 1, nb - 1));
      if (cost < best_cost) {
        best_cost = cost;
        best_axis = a;
        best_s = s; best_s1 = s1; best_s2 = s2;
        best_has1 = has1; best_has2 = has2;
      }
    }
    std::uint32_t cut[5];  // group g is [cut[g], cut[g+1])
    cut[0] = t.begin;
    cut[4] = t.end;
    int axis = best_axis;
    if (best_axis >= 0) {
      const float k = static_cast<float>(nb) / extent[axis], lo = cbounds.lo[axis];
      auto bin = [&](std::uint32_t id) { return bin_index(refs[id].centroid[axis], lo, k, nb); };
      std::uint32_t* m = std::partition(ids + t.begin, ids + t.end, [&](std::uint32_t id) { return bin(id) <= best_s; });
      cut[2] = static_cast<std::uint32_t>(m - ids);
      cut[1] = best_has1 ? static_cast<std::uint32_t>(
                               std::partition(ids + t.begin, ids + cut[2], [&](std::uint32_t id) { return bin(id) <= best_s1; }) - ids)
                         : cut[2];
      cut[3] = best_has2 ? static_cast<std::uint32_t>(
                               std::partition(ids + cut[2], ids + t.end, [&](std::uint32_t id) { return bin(id) <= best_s2; }) - ids)
                         : t.end;
    } else {
      // Coincident centroids or too deep: quarters at the object median of the widest axis.
      axis = max_axis(extent);
      auto less = [&](std::uint32_t x, std::uint32_t y) { return refs[x].centroid[axis] < refs[y].centroid[axis]; };
      cut[2] = t.begin + count / 2;
      std::nth_element(ids + t.begin, ids + cut[2], ids + t.end, less);
      cut[1] = t.begin + (cut[2] - t.begin) / 2;
      std::nth_element(ids + t.begin, ids + cut[1], ids + cut[2], less);
      cut[3] = cut[2] + (t.end - cut[2]) / 2;
      std::nth_element(ids + cut[2], ids + cut[3], ids + t.end, less);
    }
    const auto first_child = static_cast<std::uint32_t>(out.nodes.size());
    for (int g = 0; g < 4; ++g) out.nodes.emplace_back();
    out.nodes[t.node].child = first_child;
    out.nodes[t.node].axis = axis;
    out.nodes[t.node].count = 0;
    for (int g = 3; g >= 0; --g) {
      ATRACER_CHECK(cut[g + 1] - cut[g] < count, "4-way split made no progress");
      stack.push_back({first_child + static_cast<std::uint32_t>(g), cut[g], cut[g + 1], t.depth + 1});
    }
  }
}

}  // namespace atracer
