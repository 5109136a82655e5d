#include "atracer/accel/bvh/binned_sah.h"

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

struct Task {
  std::uint32_t node, begin, end, depth;
};

struct Split {
  int axis = -1;
  unsigned bin = 0;  ///< References in bins [0, bin] go left.
  float cost = kInfinity;
};

}  // namespace

void build_binned_sah(std::span<const PrimRef> refs, const BuildConfig& config, BinaryTree& out) {
  config.validate();
  const std::size_t n = refs.size();
  ATRACER_CHECK(n < 0x7fffffffu, "too many primitives for 32-bit references");
  out.nodes.clear();
  out.prim_ids.resize(n);
  std::iota(out.prim_ids.begin(), out.prim_ids.end(), 0u);
  out.depth = 0;
  out.leaves = 0;
  if (n == 0) return;
  out.nodes.reserve(2 * n - 1);
  const unsigned nb = config.bins;
  std::vector<Bin> bins(3 * static_cast<std::size_t>(nb));
  std::vector<float> right_area(nb);
  std::vector<std::uint32_t> right_count(nb);
  // Processing the smaller child first bounds the stack by log2(n) + 1.
  std::vector<Task> stack;
  stack.reserve(64);
  std::uint32_t* ids = out.prim_ids.data();

  out.nodes.emplace_back();
  stack.push_back({0, 0, static_cast<std::uint32_t>(n), 1});
  while (!stack.empty()) {
    const Task task = stack.back();
    stack.pop_back();
    out.depth = std::max(out.depth, task.depth);
    BBox bounds, cbounds;
    for (std::uint32_t i = task.begin; i < task.end; ++i) {
      bounds.extend(refs[ids[i]].bounds);
      cbounds.extend(refs[ids[i]].centroid);
    }
    out.nodes[task.node].bounds = bounds;
    const std::uint32_t count = task.end - task.begin;
    if (count <= config.max_leaf) {
      out.nodes[task.node].first = task.begin;
      out.nodes[task.node].count = count;
      ++out.leaves;
      continue;
    }

    Split best;
    const Vec3 extent = cbounds.extent();
    if (task.depth < kSahDepthLimit) {
      std::fill(bins.begin(), bins.end(), Bin{});
      float k[3];
      for (int a = 0; a < 3; ++a) k[a] = extent[a] > 0 ? static_cast<float>(nb) / extent[a] : 0.0f;
      for (std::uint32_t i = task.begin; i < task.end; ++i) {
        const PrimRef& r = refs[ids[i]];
        for (int a = 0; a < 3; ++a) {
          const unsigned b = bin_index(r.centroid[a], cbounds.lo[a], k[a], nb);
          Bin& bin = bins[a * nb + b];
          bin.bounds.extend(r.bounds);
          ++bin.count;
        }
      }
      const float inv_area = 1.0f / std::max(bounds.half_area(), 1e-30f);
      for (int a = 0; a < 3; ++a) {
        if (!(extent[a] > 0)) continue;
        const Bin* ab = &bins[a * nb];
        BBox acc;
        std::uint32_t cnt = 0;
        for (unsigned b = nb - 1; b > 0; --b) {
          acc.extend(ab[b].bounds);
          cnt += ab[b].count;
          right_area[b] = acc.half_area();
          right_count[b] = cnt;
        }
        acc = BBox{};
        cnt = 0;
        for (unsigned b = 0; b + 1 < nb; ++b) {
          acc.extend(ab[b].bounds);
          cnt += ab[b].count;
          if (cnt == 0 || right_count[b + 1] == 0) continue;
          const float cost = config.cost_traversal +
                             config.cost_intersect * inv_area *
                                 (acc.half_area() * static_cast<float>(cnt) + right_area[b + 1] * static_cast<float>(right_count[b + 1]));
          if (cost < best.cost) best = {a, b, cost};
        }
      }
    }

    std::uint32_t mid;
    if (best.axis >= 0) {
      const int a = best.axis;
      const float k = static_cast<float>(nb) / extent[a];
      const float lo = cbounds.lo[a];
      const unsigned split = best.bin;
      std::uint32_t* m = std::partition(ids + task.begin, ids + task.end, [&](std::uint32_t id) {
        return bin_index(refs[id].centroid[a], lo, k, nb) <= split;
      });
      mid = static_cast<std::uint32_t>(m - ids);
    } else {
      // Object median on the widest centroid axis (all centroids equal: any order).
      mid = task.begin + count / 2;
      const int a = max_axis(extent);
      std::nth_element(ids + task.begin, ids + mid, ids + task.end,
                       [&](std::uint32_t x, std::uint32_t y) { return refs[x].centroid[a] < refs[y].centroid[a]; });
    }
    ATRACER_CHECK(mid > task.begin && mid < task.end, "split produced an empty child");
    const auto left = static_cast<std::uint32_t>(out.nodes.size());
    out.nodes.emplace_back();
    out.nodes.emplace_back();
    out.nodes[task.node].first = left;
    out.nodes[task.node].count = 0;
    const Task l{left, task.begin, mid, task.depth + 1}, r{left + 1, mid, task.end, task.depth + 1};
    if (mid - task.begin < task.end - mid) { stack.push_back(r); stack.push_back(l); }
    else { stack.push_back(l); stack.push_back(r); }
  }
  ATRACER_CHECK(out.depth <= kBinaryStackSize, "tree deeper than the traversal stack");
}

double sah_cost(const BinaryTree& tree, const BuildConfig& config) {
  if (tree.nodes.empty()) return 0.0;
  const double root = std::max(static_cast<double>(tree.nodes[0].bounds.half_area()), 1e-30);
  double cost = 0;
  for (const BvhNode& n : tree.nodes)
    cost += static_cast<double>(n.bounds.half_area()) / root *
            (n.is_leaf() ? static_cast<double>(config.cost_intersect) * n.count : static_cast<double>(config.cost_traversal));
  return cost;
}

}  // namespace atracer
