#include "atracer/accel/sbih/four_way_sah.h"

#include <algorithm>
#include <numeric>

#include "atracer/accel/common/binning.h"
#include "atracer/accel/common/parallel_build.h"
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

struct Task { std::uint32_t node, begin, end, depth; };

/// A node's boxes: of its references' boxes and of their centroids.
struct Boxes {
  BBox bounds, cbounds;
  void merge(const Boxes& o) { bounds.extend(o.bounds); cbounds.extend(o.cbounds); }
};

/// The three planes of a node (thesis section 2.2.2) and how they sort a reference.
struct Choice {
  int axis = -1;  ///< -1: no SAH split (object-median quarters instead).
  unsigned s = 0, s1 = 0, s2 = 0;
  bool has1 = false, has2 = false;
  float lo = 0, k = 0;  ///< The binning of `axis`.
  unsigned nb = 0;
  /// Group 0..3 of a reference: bin <= s goes left, then left of s1 (group 0)
  /// or not (1), else left of s2 (2) or not (3). A side with no split of its
  /// own is all in its first group (0 or 2), the next one empty.
  unsigned group(const PrimRef& r) const {
    const unsigned b = bin_index(r.centroid[axis], lo, k, nb);
    if (b <= s) return !has1 || b <= s1 ? 0u : 1u;
    return !has2 || b <= s2 ? 2u : 3u;
  }
};

/// Per-node working memory: bins of all three axes (axis a's at a * nb).
struct Scratch {
  std::vector<Bin> bins;
  std::vector<float> right_area;
  std::vector<std::uint32_t> right_count;
  explicit Scratch(unsigned nb) : bins(3 * static_cast<std::size_t>(nb)), right_area(nb), right_count(nb) {}
};

/// The binning scale of each axis (0 for a flat axis, which is not binned).
Vec3 bin_scales(const Vec3& extent, unsigned nb) {
  Vec3 k;
  for (int a = 0; a < 3; ++a) k[a] = extent[a] > 0 ? static_cast<float>(nb) / extent[a] : 0.0f;
  return k;
}

/// Adds references ids[b, e) to the bins of every axis that is not flat.
void add_to_bins(std::span<const PrimRef> refs, const std::uint32_t* ids, std::uint32_t b, std::uint32_t e,
                 const BBox& cbounds, const Vec3& k, unsigned nb, Bin* bins) {
  for (std::uint32_t i = b; i < e; ++i) {
    const PrimRef& r = refs[ids[i]];
    for (int a = 0; a < 3; ++a) {
      if (!(k[a] > 0)) continue;
      Bin& bin = bins[static_cast<std::size_t>(a) * nb + bin_index(r.centroid[a], cbounds.lo[a], k[a], nb)];
      bin.bounds.extend(r.bounds);
      ++bin.count;
    }
  }
}

/// The best axis: three SAH sweeps on each axis (split, then each side).
Choice choose(Scratch& s, const BBox& cbounds, const Vec3& k, unsigned nb) {
  Choice best;
  float best_cost = kInfinity;
  for (int a = 0; a < 3; ++a) {
    if (!(k[a] > 0)) continue;
    const Bin* bins = s.bins.data() + static_cast<std::size_t>(a) * nb;
    unsigned sp = 0, s1 = 0, s2 = 0;
    float c = 0, c1 = 0, c2 = 0;
    if (!best_split(bins, 0, nb - 1, sp, c, s.right_area.data(), s.right_count.data())) continue;
    const bool has1 = best_split(bins, 0, sp, s1, c1, s.right_area.data(), s.right_count.data());
    const bool has2 = best_split(bins, sp + 1, nb - 1, s2, c2, s.right_area.data(), s.right_count.data());
    const float cost = (has1 ? c1 : range_cost(bins, 0, sp)) + (has2 ? c2 : range_cost(bins, sp + 1, nb - 1));
    if (cost < best_cost) {
      best_cost = cost;
      best = {a, sp, s1, s2, has1, has2, cbounds.lo[a], k[a], nb};
    }
  }
  return best;
}

/// Coincident centroids or too deep: quarters at the object median of the widest axis.
void median_quarters(std::span<const PrimRef> refs, std::uint32_t* ids, const Task& t, int axis, std::uint32_t* cut) {
  auto less = [&](std::uint32_t x, std::uint32_t y) { return refs[x].centroid[axis] < refs[y].centroid[axis]; };
  cut[0] = t.begin;
  cut[4] = t.end;
  cut[2] = t.begin + (t.end - t.begin) / 2;
  std::nth_element(ids + t.begin, ids + cut[2], ids + t.end, less);
  cut[1] = t.begin + (cut[2] - t.begin) / 2;
  std::nth_element(ids + t.begin, ids + cut[1], ids + cut[2], less);
  cut[3] = cut[2] + (t.end - cut[2]) / 2;
  std::nth_element(ids + cut[2], ids + cut[3], ids + t.end, less);
}

/// A node's bounds and, for an inner node, its axis and four groups
/// [cut[g], cut[g + 1]) (numbered by place_four).
struct FourSplit {
  BBox bounds;
  bool leaf = false;
  int axis = -1;
  std::uint32_t cut[5] = {0, 0, 0, 0, 0};
};

/// The bounds of task t's references and, when t has more than max_leaf,
/// its split. Big (phase 1 of parallel_build.h): every pass in chunks on
/// `threads` threads, bins merged in chunk order and a stable partition
/// through `tmp` (room for t's references); else std::partition on this
/// thread with the bins of `scratch`.
template <bool Big>
FourSplit split_four(std::span<const PrimRef> refs, std::uint32_t* ids, const Task& t, const BuildConfig& config,
                     Scratch& scratch, unsigned threads, std::uint32_t* tmp) {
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
  if (t.end - t.begin <= config.max_leaf) {
    out.leaf = true;
    return out;
  }
  const Vec3 extent = box.cbounds.extent();
  Choice c;
  if (t.depth < kFourWaySahDepthLimit) {
    const Vec3 k = bin_scales(extent, nb);
    if constexpr (Big) {
      scratch.bins = reduce_build_chunks(
          t.begin, t.end, threads, std::vector<Bin>(3 * static_cast<std::size_t>(nb)),
          [&](std::uint32_t b, std::uint32_t e) {
            std::vector<Bin> bins(3 * static_cast<std::size_t>(nb));
            add_to_bins(refs, ids, b, e, box.cbounds, k, nb, bins.data());
            return bins;
          },
          [](std::vector<Bin>& acc, const std::vector<Bin>& p) {
            for (std::size_t i = 0; i < acc.size(); ++i) {
              acc[i].bounds.extend(p[i].bounds);
              acc[i].count += p[i].count;
            }
          });
    } else {
      std::fill(scratch.bins.begin(), scratch.bins.end(), Bin{});
      add_to_bins(refs, ids, t.begin, t.end, box.cbounds, k, nb, scratch.bins.data());
    }
    c = choose(scratch, box.cbounds, k, nb);
  }
  std::uint32_t* cut = out.cut;
  out.axis = c.axis;
  if (c.axis < 0) {
    out.axis = max_axis(extent);
    median_quarters(refs, ids, t, out.axis, cut);
  } else if constexpr (Big) {
    const auto cuts = stable_partition_chunks<4>(ids, t.begin, t.end, tmp, threads,
                                                 [&](std::uint32_t id) { return c.group(refs[id]); });
    std::copy(cuts.begin(), cuts.end(), cut);
  } else {
    const int axis = c.axis;
    auto bin = [&](std::uint32_t id) { return bin_index(refs[id].centroid[axis], c.lo, c.k, nb); };
    cut[0] = t.begin;
    cut[4] = t.end;
    cut[2] = static_cast<std::uint32_t>(std::partition(ids + t.begin, ids + t.end, [&](std::uint32_t id) { return bin(id) <= c.s; }) - ids);
    cut[1] = c.has1 ? static_cast<std::uint32_t>(
                          std::partition(ids + t.begin, ids + cut[2], [&](std::uint32_t id) { return bin(id) <= c.s1; }) - ids)
                    : cut[2];
    cut[3] = c.has2 ? static_cast<std::uint32_t>(
                          std::partition(ids + cut[2], ids + t.end, [&](std::uint32_t id) { return bin(id) <= c.s2; }) - ids)
                    : t.end;
  }
  return out;
}

/// Writes t's node: a leaf, or an inner node whose four children are the
/// next four nodes of `nodes`; calls child(task) for children 0 to 3.
template <class Child>
void place_four(std::vector<FourWayNode>& nodes, const Task& t, const FourSplit& split, std::size_t& leaves,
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
  for (int g = 0; g < 4; ++g) nodes.emplace_back();
  for (int g = 0; g < 4; ++g) {
    ATRACER_CHECK(split.cut[g + 1] - split.cut[g] < t.end - t.begin, "4-way split made no progress");
    child(Task{first_child + static_cast<std::uint32_t>(g), split.cut[g], split.cut[g + 1], t.depth + 1});
  }
}

/// Builds the subtree of `root` (node 0 of `nodes`, which it fills) on one thread.
void build_subtree(std::span<const PrimRef> refs, std::uint32_t* ids, Task root, const BuildConfig& config,
                   std::vector<FourWayNode>& nodes, unsigned& depth, std::size_t& leaves) {
  Scratch scratch(config.bins);
  std::vector<Task> stack;
  stack.reserve(4 * kFourWayMaxDepth);
  nodes.assign(1, FourWayNode{});
  root.node = 0;
  stack.push_back(root);
  while (!stack.empty()) {
    const Task t = stack.back();
    stack.pop_back();
    depth = std::max(depth, t.depth);
    const FourSplit split = split_four<false>(refs, ids, t, config, scratch, 1, nullptr);
    const std::size_t top = stack.size();
    place_four(nodes, t, split, leaves, [&](const Task& c) { stack.push_back(c); });
    std::reverse(stack.begin() + static_cast<std::ptrdiff_t>(top), stack.end());  // child 0 on top
  }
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
  const unsigned nb = config.bins, threads = std::max(1u, config.threads);
  std::uint32_t* ids = out.prim_ids.data();
  const std::uint32_t big = std::max(kSubtreeRefs, config.max_leaf);

  // Phase 1 (parallel_build.h): the big nodes, a level at a time; the small
  // ones are listed as subtrees.
  std::vector<Task> subtrees;
  std::vector<std::uint32_t> tmp(n > big ? n : 0);
  out.nodes.emplace_back();
  split_big_tasks(
      Task{0, 0, static_cast<std::uint32_t>(n), 1}, [&](const Task& t) { return t.end - t.begin > big; }, threads, subtrees,
      [&](const Task& t, unsigned th) {
        Scratch scratch(nb);
        return split_four<true>(refs, ids, t, config, scratch, th, tmp.data() + t.begin);
      },
      [&](const Task& t, const FourSplit& split, std::vector<Task>& next) {
        out.depth = std::max(out.depth, t.depth);
        place_four(out.nodes, t, split, out.leaves, [&](const Task& c) { next.push_back(c); });
      });

  // Phase 2: each subtree on one thread into nodes of its own, then appended
  // in list order (its root takes the slot its parent reserved).
  std::vector<BuiltSubtree<FourWayNode>> built(subtrees.size());
  parallel_for(subtrees.size(), threads, [&](std::size_t i, unsigned) {
    build_subtree(refs, ids, subtrees[i], config, built[i].nodes, built[i].depth, built[i].leaves);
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
