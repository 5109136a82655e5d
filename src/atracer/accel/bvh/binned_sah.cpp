#include "atracer/accel/bvh/binned_sah.h"

#include <algorithm>
#include <bit>
#include <optional>
#include <numeric>
#include <utility>

#include "atracer/accel/bvh/sah_bins.h"
#include "atracer/accel/common/binning.h"
#include "atracer/accel/common/build_tasks.h"
#include "atracer/accel/common/parallel_build.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/simd/simd.h"
#include "atracer/util/aligned.h"
#include "atracer/util/error.h"
#include "atracer/util/parallel.h"

namespace atracer {
namespace {

using sah::f4;
using sah::Ref;
using sah::centre;
using sah::Box4;
using sah::Bins;
using sah::Binner;
using sah::SideTest;
using sah::Split;
using sah::SweepScratch;
using sah::sah_count;
using sah::best_split;
using sah::range_bounds;

struct Task {
  std::uint32_t node, begin, end, depth;
  Box4 bounds, cbounds;  ///< Of the references' boxes and of their centroids.
};

/// Object median on the widest centroid axis, ties broken by primitive index
/// so that the order is unique: refs[begin, mid) <= refs[mid, end).
std::uint32_t median_split(Ref* refs, std::uint32_t begin, std::uint32_t end, const Box4& cbounds) {
  const f4 e = cbounds.hi - cbounds.lo;
  const int a = max_axis(Vec3{e[0], e[1], e[2]});
  const std::uint32_t mid = begin + (end - begin) / 2;
  std::nth_element(refs + begin, refs + mid, refs + end, [a](const Ref& x, const Ref& y) {
    const float cx = centre(x)[a], cy = centre(y)[a];
    return cx < cy || (cx == cy && x.id() < y.id());
  });
  return mid;
}

/// The fewest bins a node is binned with (the thesis's default, so its trees
/// keep every bin).
constexpr unsigned kFewBins = 8;

/// The bins a node of `count` references is binned with, of `nb`: Embree's
/// 4 + count / 20 (heuristic_binning.h's BinMapping), at least kFewBins; a
/// tree of 8 bins (the thesis's default) keeps all of them at every node.
unsigned bins_for(unsigned nb, std::uint32_t count) {
  return std::min(nb, std::max(kFewBins, 4 + count / 20));
}

/// A subtree one worker built whole: nodes [first, first + count) of its
/// worker's nodes (build_binned_sah's worker_nodes), root first, whose
/// inner nodes' links are indices into those nodes.
struct PooledSubtree {
  unsigned worker = 0;
  std::size_t first = 0, count = 0;
  unsigned depth = 0;
  std::size_t leaves = 0;
};

/// Builds the subtree of `root` (whose refs are [root.begin, root.end)) at
/// the end of `nodes`, depth-first with an explicit stack, smaller child
/// first; the references are partitioned in place. Sets `sub` but its worker.
void build_subtree(Ref* refs, const Task& root, const BuildConfig& config, LeafRule rule, AlignedVector<BvhNode>& nodes,
                   PooledSubtree& sub) {
  const std::size_t base = nodes.size(), most = base + 2 * static_cast<std::size_t>(root.end - root.begin) - 1;
  if (nodes.capacity() < most) nodes.reserve(std::max(most, 2 * nodes.capacity()));
  unsigned depth = 0;
  std::size_t leaves = 0;
  const unsigned nb = config.bins;
  Bins bins(nb);
  SweepScratch sweep(nb);
  std::vector<Task> stack;
  stack.reserve(64);
  nodes.emplace_back();
  stack.push_back(root);
  stack.back().node = static_cast<std::uint32_t>(base);
  while (!stack.empty()) {
    const Task task = stack.back();
    stack.pop_back();
    depth = std::max(depth, task.depth);
    BvhNode& node = nodes[task.node];
    node.bounds = task.bounds.bbox();
    const std::uint32_t count = task.end - task.begin;
    const bool may_leaf = count <= config.max_leaf;
    Split best;
    // A node gains little from many more bins than a twentieth of its
    // references (at least kFewBins): fewer bins to clear and sweep.
    const unsigned node_bins = bins_for(nb, count);
    const Binner binner(task.cbounds, node_bins);
    if (may_leaf && (!rule.pack || count == 1 || task.depth >= kSahDepthLimit)) {
      best.axis = -2;  // a leaf without looking for a split
    } else if (task.depth < kSahDepthLimit) {
      bins.reset(node_bins);
      binner.add(refs, task.begin, task.end, bins);
      best = best_split(config, task.bounds, task.cbounds, bins, sweep, rule.pack);
    }
    // SAH termination: the split's cost is relative to this node's area, like the leaf's.
    if (best.axis == -2 || (may_leaf && (best.axis < 0 || config.cost_intersect * sah_count(count, rule.pack) <= best.cost))) {
      node.first = task.begin;
      node.count = count;
      ++leaves;
      continue;
    }
    Task l{0, task.begin, 0, task.depth + 1, {}, {}}, r{0, 0, task.end, task.depth + 1, {}, {}};
    if (best.axis >= 0) {
      // Hoare partition; the children's centroid boxes are gathered on the
      // way, in locals (in the tasks, which are stored later, gcc kept them
      // in memory: a load and a store a reference, each waiting on the last).
      const SideTest left_of(binner, best.axis, best.bin);
      Ref* lo = refs + task.begin;
      Ref* hi = refs + task.end;
      Box4 lcb, rcb;
      for (;;) {
        while (lo < hi && left_of(*lo)) lcb.extend(centre(*lo++));
        while (lo < hi && !left_of(hi[-1])) rcb.extend(centre(*--hi));
        if (lo == hi) break;
        --hi;
        std::swap(*lo, *hi);
        lcb.extend(centre(*lo++));
        rcb.extend(centre(*hi));
      }
      l.cbounds = lcb;
      r.cbounds = rcb;
      l.end = r.begin = static_cast<std::uint32_t>(lo - refs);
      l.bounds = best.left;
      r.bounds = best.right;
    } else {
      l.end = r.begin = median_split(refs, task.begin, task.end, task.cbounds);
      std::tie(l.bounds, l.cbounds) = range_bounds(refs, l.begin, l.end);
      std::tie(r.bounds, r.cbounds) = range_bounds(refs, r.begin, r.end);
    }
    ATRACER_CHECK(l.end > task.begin && l.end < task.end, "split produced an empty child");
    const auto left = static_cast<std::uint32_t>(nodes.size());
    nodes[task.node].first = left;
    nodes[task.node].count = 0;
    nodes.emplace_back();
    nodes.emplace_back();
    l.node = left;
    r.node = left + 1;
    if (l.end - l.begin < r.end - r.begin) { stack.push_back(r); stack.push_back(l); }
    else { stack.push_back(l); stack.push_back(r); }
  }
  sub.first = base;
  sub.count = nodes.size() - base;
  sub.depth = depth;
  sub.leaves = leaves;
}

/// Nodes with more references than this are split by split_big_node, each
/// child a task of its own; smaller ones are whole subtrees, one task each.
constexpr std::uint32_t kSubtreeSize = kSubtreeRefs;  // parallel_build.h's, shared by every builder
/// References per chunk of a big node's binning and partition (and of the
/// root's set-up pass).
constexpr std::uint32_t kChunk = kBuildChunk;

/// Ranges of references in order, and the k-th reference over all of them.
struct Ranges {
  std::vector<std::uint32_t> begin, before;  ///< Each range's first index, and how many precede it.
  std::uint32_t total = 0;
  void add(std::uint32_t b, std::uint32_t e) {
    if (e <= b) return;
    begin.push_back(b);
    before.push_back(total);
    total += e - b;
  }
  /// The range that holds the k-th reference.
  std::size_t range_of(std::uint32_t k) const {
    return static_cast<std::size_t>(std::upper_bound(before.begin(), before.end(), k) - before.begin()) - 1;
  }
};

/// Splits one big node (more than kSubtreeSize references) into its two
/// children's tasks, over `threads` threads in kChunk chunks (BuildTasks'
/// wide splits pass all threads, its workers 1), in place: binning (one
/// set of bins per chunk), then each chunk partitioned on its own (Hoare, in
/// cache), then the right-side references left of the split swapped with
/// the left-side ones right of it, the k-th of one with the k-th of the
/// other. The scatter into a second array this replaced needed 32 more
/// bytes a reference, which a first build page-faults in. Every step gives
/// the same result for any thread count: bins are unions and sums, the
/// chunks are fixed and the swaps pair fixed positions.
std::pair<Task, Task> split_big_node(Ref* refs, const Task& task, const BuildConfig& config, unsigned pack,
                                     unsigned threads) {
  const unsigned nb = config.bins;
  const std::uint32_t count = task.end - task.begin;
  const std::size_t chunks = (count + kChunk - 1) / kChunk;
  auto chunk_range = [&](std::size_t c) {
    const auto b = static_cast<std::uint32_t>(task.begin + c * kChunk);
    return std::pair<std::uint32_t, std::uint32_t>{b, std::min(b + kChunk, task.end)};
  };
  Task l{0, task.begin, 0, task.depth + 1, {}, {}}, r{0, 0, task.end, task.depth + 1, {}, {}};
  const Binner binner(task.cbounds, nb);
  Split best;
  std::vector<Bins> chunk_bins;
  if (task.depth < kSahDepthLimit) {
    chunk_bins.assign(chunks, Bins(nb));
    parallel_for(chunks, threads, [&](std::size_t c, unsigned) {
      const auto [b, e] = chunk_range(c);
      binner.add(refs, b, e, chunk_bins[c]);
    });
    Bins all = chunk_bins[0];
    for (std::size_t c = 1; c < chunks; ++c) all.merge(chunk_bins[c]);
    SweepScratch sweep(nb);
    best = best_split(config, task.bounds, task.cbounds, all, sweep, pack);
  }
  if (best.axis < 0) {
    l.end = r.begin = median_split(refs, task.begin, task.end, task.cbounds);
    std::tie(l.bounds, l.cbounds) = range_bounds(refs, l.begin, l.end);
    std::tie(r.bounds, r.cbounds) = range_bounds(refs, r.begin, r.end);
    return {l, r};
  }
  // Each chunk partitioned in place: its left side (Binner's own bin on the
  // split axis, which the bins counted) first, the centroid boxes of both.
  const auto axis = static_cast<int>(best.axis);
  const auto split_bin = static_cast<int>(best.bin);
  auto left_of = [&](const Ref& x) { return binner(centre(x))[axis] <= split_bin; };
  std::vector<Box4> lc(chunks), rc(chunks);
  std::vector<std::uint32_t> chunk_mid(chunks);
  parallel_for(chunks, threads, [&](std::size_t c, unsigned) {
    const auto [b, e] = chunk_range(c);
    Ref* lo = refs + b;
    Ref* hi = refs + e;
    Box4 lb, rb;
    for (;;) {
      while (lo < hi && left_of(*lo)) lb.extend(centre(*lo++));
      while (lo < hi && !left_of(hi[-1])) rb.extend(centre(*--hi));
      if (lo == hi) break;
      --hi;
      std::swap(*lo, *hi);
      lb.extend(centre(*lo++));
      rb.extend(centre(*hi));
    }
    chunk_mid[c] = static_cast<std::uint32_t>(lo - refs);
    lc[c] = lb;
    rc[c] = rb;
  });
  std::uint32_t mid = task.begin;
  for (std::size_t c = 0; c < chunks; ++c) {
    const std::uint32_t* counts = &chunk_bins[c].count[static_cast<unsigned>(axis) * nb];
    const std::uint32_t left = chunk_mid[c] - chunk_range(c).first;
    ATRACER_CHECK(left == std::accumulate(counts, counts + best.bin + 1, 0u), "binned and partitioned left counts differ");
    mid += left;
    l.cbounds.extend(lc[c]);
    r.cbounds.extend(rc[c]);
  }
  // The misplaced: right sides before mid, left sides after it, as many of each.
  Ranges rights, lefts;
  for (std::size_t c = 0; c < chunks; ++c) {
    const auto [b, e] = chunk_range(c);
    rights.add(chunk_mid[c], std::min(e, mid));
    lefts.add(std::max(b, mid), chunk_mid[c]);
  }
  ATRACER_CHECK(rights.total == lefts.total, "misplaced references do not pair up");
  const std::size_t pieces = (rights.total + kChunk - 1) / kChunk;
  parallel_for(pieces, threads, [&](std::size_t p, unsigned) {
    const auto k0 = static_cast<std::uint32_t>(p * kChunk);
    const std::uint32_t k1 = std::min(rights.total, k0 + kChunk);
    std::size_t i = rights.range_of(k0), j = lefts.range_of(k0);
    for (std::uint32_t k = k0; k < k1; ++k) {
      while (i + 1 < rights.before.size() && rights.before[i + 1] <= k) ++i;
      while (j + 1 < lefts.before.size() && lefts.before[j + 1] <= k) ++j;
      std::swap(refs[rights.begin[i] + (k - rights.before[i])], refs[lefts.begin[j] + (k - lefts.before[j])]);
    }
  });
  l.end = r.begin = mid;
  l.bounds = best.left;
  r.bounds = best.right;
  return {l, r};
}

/// The scheduler (build_tasks.h): a split leaves nothing for the layout
/// but its task's bounds.
struct NoSplit {};
using Tasks = BuildTasks<Task, NoSplit, PooledSubtree>;

}  // namespace

BuildRef* build_refs(BuildScratch& scratch, std::size_t n) { return BuildScratch::room<Ref>(scratch.refs, n); }

void build_binned_sah(std::span<const PrimRef> prims, const BuildConfig& config, BinaryTree& out,
                      BuildScratch* scratch, LeafRule leaf) {
  BuildScratch local;
  BuildScratch& mem = scratch ? *scratch : local;
  const std::size_t n = prims.size();
  ATRACER_CHECK(n < 0x7f800000u, "too many primitives for 32-bit references");
  Ref* const refs = build_refs(mem, n);
  const unsigned threads = std::max(1u, config.threads);
  parallel_chunks(n, n > kChunk ? threads : 1, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) refs[i].set(prims[i].bounds, static_cast<std::uint32_t>(i));
  });
  build_binned_sah(n, config, out, mem, leaf);
}

void build_binned_sah(std::size_t n, const BuildConfig& config, BinaryTree& out, BuildScratch& mem, LeafRule leaf) {
  config.validate();
  ATRACER_CHECK(n < 0x7f800000u, "too many primitives for 32-bit references");
  out.nodes.clear();
  reserve_huge(out.prim_ids, n);
  out.prim_ids.resize(n);
  out.depth = 0;
  out.leaves = 0;
  if (n == 0) return;
  reserve_huge(out.nodes, 2 * n - 1);
  const unsigned threads = std::max(1u, config.threads);
  // Each worker builds its subtrees into nodes of its own, one block of
  // huge pages (AlignedVector) that the layout copies from and that is
  // freed before the collapse and the packs need memory: a fault a 2 MiB
  // page at the next build, where a vector of its own for each subtree (4,096
  // references: 256 KiB, too small to be huge) had cost a rebuild 1,876 4 KiB
  // faults at 1M triangles. Room for about 2.5 times a worker's share of a
  // tree of leaves of 4 or 5 references (nodes never written take no
  // memory); it grows where a worker takes more.
  std::vector<AlignedVector<BvhNode>> worker_nodes(threads);
  for (auto& w : worker_nodes) w.reserve(n / threads + 1);

  // The root's boxes.
  ATRACER_CHECK(mem.refs.size() >= n * sizeof(Ref), "build_binned_sah: fewer references than build_refs made room for");
  Ref* const refs = reinterpret_cast<Ref*>(mem.refs.data());  // as build_refs gave them, written since
  const std::size_t root_chunks = (n + kChunk - 1) / kChunk;
  std::vector<std::pair<Box4, Box4>> root_parts(root_chunks);
  parallel_for(root_chunks, n > kChunk ? threads : 1, [&](std::size_t c, unsigned) {
    const std::size_t b = c * kChunk, e = std::min(n, b + kChunk);
    root_parts[c] = range_bounds(refs, static_cast<std::uint32_t>(b), static_cast<std::uint32_t>(e));
  });
  Task root{0, 0, static_cast<std::uint32_t>(n), 1, {}, {}};
  for (const auto& [b, c] : root_parts) {
    root.bounds.extend(b);
    root.cbounds.extend(c);
  }

  // The nodes as tasks (see BuildTasks): a node of more than kSubtreeSize
  // references is split, its children becoming tasks, with its passes on all
  // threads while it holds most of the references; a smaller one is a whole
  // subtree, built by one thread into nodes of its own, which then gives
  // its leaf order.
  Tasks tasks(root);
  tasks.run(
      threads, [](const Task& t) { return std::size_t{t.end - t.begin}; },
      [](const Task& t) { return t.end - t.begin > kSubtreeSize; }, [](const Task& t) { return std::size_t{t.end - t.begin}; },
      [&](const Task& t, unsigned th, std::vector<Task>& kids) {
        auto [l, r] = split_big_node(refs, t, config, leaf.pack, th);
        ATRACER_CHECK(l.end > t.begin && l.end < t.end, "split produced an empty child");
        kids.push_back(l);
        kids.push_back(r);
        return NoSplit{};
      },
      [&](const Task& t, PooledSubtree& built, unsigned worker) {
        built.worker = worker;
        build_subtree(refs, t, config, leaf, worker_nodes[worker], built);
        for (std::uint32_t k = t.begin; k < t.end; ++k) out.prim_ids[k] = refs[k].id();
      });

  // The layout (BuildTasks::lay_out): the split nodes breadth-first, each
  // one's children the next two nodes, then the subtrees in the walk's
  // order, as append_subtree would append them (each one's root takes the
  // slot its parent reserved, the rest follow): their places first, then
  // the copies on all threads.
  out.nodes.emplace_back();
  struct Placed {
    const PooledSubtree* sub;
    std::uint32_t slot, base;  ///< Its root's node; node j > 0 goes to base + j.
  };
  std::vector<Placed> placed;
  std::size_t laid = 0;  // the nodes laid out so far
  tasks.lay_out(
      [&](const Tasks::Record& rec, std::uint32_t first) {
        lay_out_split_node(out, rec.node, first, rec.task.bounds.bbox(), rec.task.depth);
      },
      [&](const Tasks::Record& rec) {
        if (placed.empty()) laid = out.nodes.size();
        placed.push_back({&rec.built, rec.node, static_cast<std::uint32_t>(laid - 1)});
        laid += rec.built.count - 1;
        out.depth = std::max(out.depth, rec.built.depth);
        out.leaves += rec.built.leaves;
      });
  if (!placed.empty()) out.nodes.resize(laid);
  parallel_for(placed.size(), n > kChunk ? threads : 1, [&](std::size_t i, unsigned) {
    const Placed& p = placed[i];
    const BvhNode* sub = worker_nodes[p.sub->worker].data() + p.sub->first;
    // A link into the worker's nodes, at first + j, becomes base + j.
    const auto shift = static_cast<std::uint32_t>(p.base - p.sub->first);
    auto relink = [shift](BvhNode node) {
      if (!node.is_leaf()) node.first += shift;
      return node;
    };
    out.nodes[p.slot] = relink(sub[0]);
    for (std::size_t j = 1; j < p.sub->count; ++j) out.nodes[p.base + j] = relink(sub[j]);
  });
  ATRACER_CHECK(out.depth <= kBinaryStackSize, "tree deeper than the traversal stack");
}

double sah_cost(const BinaryTree& tree, const BuildConfig& config) {
  if (tree.nodes.empty()) return 0.0;
  // Summed as Bvh::refit's reverse sweep sums it, so that a refit to the
  // build's positions gives back this cost exactly.
  SahSum sah{config.cost_traversal, config.cost_intersect};
  for (std::size_t k = tree.nodes.size(); k-- > 0;) {
    const BvhNode& n = tree.nodes[k];
    if (n.is_leaf()) sah.leaf(n.bounds, n.count);
    else sah.inner(n.bounds);
  }
  return sah.cost(tree.nodes[0].bounds);
}

}  // namespace atracer
