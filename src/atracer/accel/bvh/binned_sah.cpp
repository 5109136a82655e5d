#include "atracer/accel/bvh/binned_sah.h"

#include <algorithm>
#include <numeric>

#include "atracer/accel/common/binning.h"
#include "atracer/util/error.h"
#include "atracer/util/parallel.h"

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

namespace {

/// Nodes with more references than this are split in the first, breadth-first
/// phase; smaller ones are whole subtrees built one per task in the second.
constexpr std::uint32_t kSubtreeSize = 4096;
/// References per chunk of a node's binning and partition when a level has
/// fewer nodes than threads (the top levels).
constexpr std::uint32_t kChunk = 8192;

struct Scratch {
  std::vector<Bin> bins;
  std::vector<float> right_area;
  std::vector<std::uint32_t> right_count;
  explicit Scratch(unsigned nb) : bins(3 * static_cast<std::size_t>(nb)), right_area(nb), right_count(nb) {}
};

struct NodeBounds {
  BBox bounds, cbounds;
};

NodeBounds range_bounds(std::span<const PrimRef> refs, const std::uint32_t* ids, std::uint32_t begin, std::uint32_t end) {
  NodeBounds nb;
  for (std::uint32_t i = begin; i < end; ++i) {
    nb.bounds.extend(refs[ids[i]].bounds);
    nb.cbounds.extend(refs[ids[i]].centroid);
  }
  return nb;
}

/// Bin scale per axis: bins over the centroid bounds (0 on a flat axis).
void bin_scale(const Vec3& extent, unsigned nb, float k[3]) {
  for (int a = 0; a < 3; ++a) k[a] = extent[a] > 0 ? static_cast<float>(nb) / extent[a] : 0.0f;
}

void bin_range(std::span<const PrimRef> refs, const std::uint32_t* ids, std::uint32_t begin, std::uint32_t end,
               const BBox& cbounds, const float k[3], unsigned nb, Bin* bins) {
  for (std::uint32_t i = begin; i < end; ++i) {
    const PrimRef& r = refs[ids[i]];
    for (int a = 0; a < 3; ++a) {
      Bin& bin = bins[a * nb + bin_index(r.centroid[a], cbounds.lo[a], k[a], nb)];
      bin.bounds.extend(r.bounds);
      ++bin.count;
    }
  }
}

/// The cheapest bin boundary over the three axes (axis -1: none, e.g. all centroids equal).
Split best_split(const BuildConfig& config, const BBox& bounds, const Vec3& extent, Scratch& s) {
  Split best;
  const unsigned nb = config.bins;
  const float inv_area = 1.0f / std::max(bounds.half_area(), 1e-30f);
  for (int a = 0; a < 3; ++a) {
    if (!(extent[a] > 0)) continue;
    const Bin* ab = &s.bins[a * nb];
    BBox acc;
    std::uint32_t cnt = 0;
    for (unsigned b = nb - 1; b > 0; --b) {
      acc.extend(ab[b].bounds);
      cnt += ab[b].count;
      s.right_area[b] = acc.half_area();
      s.right_count[b] = cnt;
    }
    acc = BBox{};
    cnt = 0;
    for (unsigned b = 0; b + 1 < nb; ++b) {
      acc.extend(ab[b].bounds);
      cnt += ab[b].count;
      if (cnt == 0 || s.right_count[b + 1] == 0) continue;
      const float cost = config.cost_traversal +
                         config.cost_intersect * inv_area *
                             (acc.half_area() * static_cast<float>(cnt) + s.right_area[b + 1] * static_cast<float>(s.right_count[b + 1]));
      if (cost < best.cost) best = {a, b, cost};
    }
  }
  return best;
}

/// Builds the subtree over ids[begin, end) into `nodes` (its root is nodes[0]),
/// depth-first with an explicit stack, smaller child first; the references are
/// partitioned in place.
void build_subtree(std::span<const PrimRef> refs, std::uint32_t* ids, std::uint32_t begin, std::uint32_t end,
                   unsigned root_depth, const BuildConfig& config, std::vector<BvhNode>& nodes, unsigned& depth,
                   std::size_t& leaves) {
  nodes.clear();
  nodes.reserve(2 * static_cast<std::size_t>(end - begin) - 1);
  depth = 0;
  leaves = 0;
  const unsigned nb = config.bins;
  Scratch scratch(nb);
  std::vector<Task> stack;
  stack.reserve(64);
  nodes.emplace_back();
  stack.push_back({0, begin, end, root_depth});
  while (!stack.empty()) {
    const Task task = stack.back();
    stack.pop_back();
    depth = std::max(depth, task.depth);
    const NodeBounds nbd = range_bounds(refs, ids, task.begin, task.end);
    nodes[task.node].bounds = nbd.bounds;
    const std::uint32_t count = task.end - task.begin;
    if (count <= config.max_leaf) {
      nodes[task.node].first = task.begin;
      nodes[task.node].count = count;
      ++leaves;
      continue;
    }
    Split best;
    const Vec3 extent = nbd.cbounds.extent();
    if (task.depth < kSahDepthLimit) {
      std::fill(scratch.bins.begin(), scratch.bins.end(), Bin{});
      float k[3];
      bin_scale(extent, nb, k);
      bin_range(refs, ids, task.begin, task.end, nbd.cbounds, k, nb, scratch.bins.data());
      best = best_split(config, nbd.bounds, extent, scratch);
    }
    std::uint32_t mid;
    if (best.axis >= 0) {
      const int a = best.axis;
      const float k = static_cast<float>(nb) / extent[a];
      const float lo = nbd.cbounds.lo[a];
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
    const auto left = static_cast<std::uint32_t>(nodes.size());
    nodes.emplace_back();
    nodes.emplace_back();
    nodes[task.node].first = left;
    nodes[task.node].count = 0;
    const Task l{left, task.begin, mid, task.depth + 1}, r{left + 1, mid, task.end, task.depth + 1};
    if (mid - task.begin < task.end - mid) { stack.push_back(r); stack.push_back(l); }
    else { stack.push_back(l); stack.push_back(r); }
  }
}

/// Splits one big node of the first phase (more than kSubtreeSize references):
/// binning and a stable partition, over `threads` threads in kChunk chunks.
/// Every step gives the same result for any thread count: bins are unions and
/// sums, and a stable partition is unique.
struct BigSplit {
  BBox bounds;
  std::uint32_t mid = 0;
};

BigSplit split_big_node(std::span<const PrimRef> refs, std::uint32_t* ids, std::uint32_t* tmp, const Task& task,
                        const BuildConfig& config, unsigned threads) {
  const unsigned nb = config.bins;
  const std::uint32_t count = task.end - task.begin;
  const std::size_t chunks = (count + kChunk - 1) / kChunk;
  auto chunk_range = [&](std::size_t c) {
    const auto b = static_cast<std::uint32_t>(task.begin + c * kChunk);
    return std::pair<std::uint32_t, std::uint32_t>{b, std::min(b + kChunk, task.end)};
  };
  std::vector<NodeBounds> part(chunks);
  parallel_for(chunks, threads, [&](std::size_t c, unsigned) {
    const auto [b, e] = chunk_range(c);
    part[c] = range_bounds(refs, ids, b, e);
  });
  NodeBounds nbd;
  for (const auto& p : part) {
    nbd.bounds.extend(p.bounds);
    nbd.cbounds.extend(p.cbounds);
  }
  const Vec3 extent = nbd.cbounds.extent();
  Split best;
  if (task.depth < kSahDepthLimit) {
    float k[3];
    bin_scale(extent, nb, k);
    std::vector<Bin> chunk_bins(chunks * 3 * nb);
    parallel_for(chunks, threads, [&](std::size_t c, unsigned) {
      const auto [b, e] = chunk_range(c);
      bin_range(refs, ids, b, e, nbd.cbounds, k, nb, &chunk_bins[c * 3 * nb]);
    });
    Scratch scratch(nb);
    for (std::size_t c = 0; c < chunks; ++c)
      for (std::size_t i = 0; i < 3 * static_cast<std::size_t>(nb); ++i) {
        scratch.bins[i].bounds.extend(chunk_bins[c * 3 * nb + i].bounds);
        scratch.bins[i].count += chunk_bins[c * 3 * nb + i].count;
      }
    best = best_split(config, nbd.bounds, extent, scratch);
  }
  BigSplit out;
  out.bounds = nbd.bounds;
  if (best.axis < 0) {
    // Object median on the widest centroid axis, ties broken by reference id
    // (all centroids equal: the median by id).
    out.mid = task.begin + count / 2;
    const int a = max_axis(extent);
    std::nth_element(ids + task.begin, ids + out.mid, ids + task.end, [&](std::uint32_t x, std::uint32_t y) {
      const float cx = refs[x].centroid[a], cy = refs[y].centroid[a];
      return cx < cy || (cx == cy && x < y);
    });
    return out;
  }
  const int a = best.axis;
  const float k = static_cast<float>(nb) / extent[a];
  const float lo = nbd.cbounds.lo[a];
  auto goes_left = [&](std::uint32_t id) { return bin_index(refs[id].centroid[a], lo, k, nb) <= best.bin; };
  // Stable partition: mark and count the left references per chunk, then scatter both sides in order.
  std::vector<std::uint8_t> left_flag(count);
  std::vector<std::uint32_t> lefts(chunks);
  parallel_for(chunks, threads, [&](std::size_t c, unsigned) {
    const auto [b, e] = chunk_range(c);
    std::uint32_t n = 0;
    for (std::uint32_t i = b; i < e; ++i) {
      const bool l = goes_left(ids[i]);
      left_flag[i - task.begin] = l ? 1 : 0;
      n += l ? 1u : 0u;
    }
    lefts[c] = n;
  });
  std::vector<std::uint32_t> left_at(chunks), right_at(chunks);
  std::uint32_t total_left = 0;
  for (std::size_t c = 0; c < chunks; ++c) {
    left_at[c] = total_left;
    total_left += lefts[c];
  }
  for (std::size_t c = 0; c < chunks; ++c) right_at[c] = total_left + static_cast<std::uint32_t>(c * kChunk) - left_at[c];
  parallel_for(chunks, threads, [&](std::size_t c, unsigned) {
    const auto [b, e] = chunk_range(c);
    std::uint32_t l = left_at[c], r = right_at[c];
    for (std::uint32_t i = b; i < e; ++i) tmp[left_flag[i - task.begin] ? l++ : r++] = ids[i];
  });
  std::copy(tmp, tmp + count, ids + task.begin);
  out.mid = task.begin + total_left;
  return out;
}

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
  std::uint32_t* ids = out.prim_ids.data();
  const unsigned threads = std::max(1u, config.threads);

  // Phase 1, breadth-first: split every node with more than kSubtreeSize
  // references, a level at a time (its nodes on parallel threads, or, while a
  // level has fewer nodes than threads, each node's passes in parallel chunks).
  // Children are numbered in the level's order, so the numbering does not
  // depend on the thread count either.
  std::vector<std::uint32_t> tmp;
  std::vector<Task> level{{0, 0, static_cast<std::uint32_t>(n), 1}}, subtrees;
  out.nodes.emplace_back();
  while (!level.empty()) {
    std::vector<Task> big;
    for (const Task& t : level) (t.end - t.begin > kSubtreeSize ? big : subtrees).push_back(t);
    if (big.empty()) break;
    if (tmp.empty()) tmp.resize(n);
    std::vector<BigSplit> splits(big.size());
    if (big.size() < threads) {
      for (std::size_t i = 0; i < big.size(); ++i)
        splits[i] = split_big_node(refs, ids, tmp.data() + big[i].begin, big[i], config, threads);
    } else {
      parallel_for(big.size(), threads, [&](std::size_t i, unsigned) {
        splits[i] = split_big_node(refs, ids, tmp.data() + big[i].begin, big[i], config, 1);
      });
    }
    level.clear();
    for (std::size_t i = 0; i < big.size(); ++i) {
      const Task& t = big[i];
      ATRACER_CHECK(splits[i].mid > t.begin && splits[i].mid < t.end, "split produced an empty child");
      out.depth = std::max(out.depth, t.depth);
      const auto left = static_cast<std::uint32_t>(out.nodes.size());
      out.nodes.emplace_back();
      out.nodes.emplace_back();
      out.nodes[t.node].bounds = splits[i].bounds;
      out.nodes[t.node].first = left;
      out.nodes[t.node].count = 0;
      level.push_back({left, t.begin, splits[i].mid, t.depth + 1});
      level.push_back({left + 1, splits[i].mid, t.end, t.depth + 1});
    }
  }

  // Phase 2: every small node is a subtree, built whole by one task into nodes
  // of its own, then appended in the order of the list (the subtree's root
  // takes the slot its parent reserved).
  struct Built {
    std::vector<BvhNode> nodes;
    unsigned depth = 0;
    std::size_t leaves = 0;
  };
  std::vector<Built> built(subtrees.size());
  parallel_for(subtrees.size(), threads, [&](std::size_t i, unsigned) {
    const Task& t = subtrees[i];
    build_subtree(refs, ids, t.begin, t.end, t.depth, config, built[i].nodes, built[i].depth, built[i].leaves);
  });
  for (std::size_t i = 0; i < subtrees.size(); ++i) {
    const std::vector<BvhNode>& local = built[i].nodes;
    const auto base = static_cast<std::uint32_t>(out.nodes.size()) - 1;  // local node j > 0 goes to base + j
    auto place = [&](BvhNode node) {
      if (!node.is_leaf()) node.first += base;
      return node;
    };
    out.nodes[subtrees[i].node] = place(local[0]);
    for (std::size_t j = 1; j < local.size(); ++j) out.nodes.push_back(place(local[j]));
    out.depth = std::max(out.depth, built[i].depth);
    out.leaves += built[i].leaves;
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
