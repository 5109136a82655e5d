#include "atracer/accel/bvh/binned_sah.h"

#include <algorithm>
#include <bit>
#include <optional>
#include <numeric>
#include <utility>

#include "atracer/accel/common/binning.h"
#include "atracer/accel/common/build_tasks.h"
#include "atracer/accel/common/parallel_build.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/simd/simd.h"
#include "atracer/util/error.h"
#include "atracer/util/parallel.h"

namespace atracer {
namespace {

using f4 = simd::vfloat<4>;

/// A reference as the builder moves it: bounds and centroid as SIMD vectors,
/// the primitive's index in the bits of lo's fourth lane. The builder sorts
/// these themselves, not indices into the PrimRefs, so every pass reads
/// consecutive memory.
struct alignas(16) Ref {
  f4 lo, hi, c;
  std::uint32_t id() const { return std::bit_cast<std::uint32_t>(lo[3]); }
};

/// A box as two SIMD vectors (fourth lanes ignored); default empty. Extending
/// by a NaN coordinate leaves the box as it was, like BBox::extend.
struct Box4 {
  f4 lo = f4::broadcast(kInfinity), hi = f4::broadcast(-kInfinity);
  void extend(const f4& l, const f4& h) { lo = simd::min(l, lo); hi = simd::max(h, hi); }
  void extend(const f4& p) { extend(p, p); }
  void extend(const Box4& b) { extend(b.lo, b.hi); }
  /// Half the surface area of a non-empty box.
  float half_area() const {
    const f4 d = hi - lo;
    return d[0] * d[1] + d[1] * d[2] + d[2] * d[0];
  }
  BBox bbox() const { return {{lo[0], lo[1], lo[2]}, {hi[0], hi[1], hi[2]}}; }
};

struct Task {
  std::uint32_t node, begin, end, depth;
  Box4 bounds, cbounds;  ///< Of the references' boxes and of their centroids.
  std::uint32_t buf = 0;  ///< Which of the first phase's two arrays holds the references (0: refs, 1: tmp).
};

/// Bins of one node over the three axes: box and count per axis and bin.
struct Bins {
  unsigned nb;
  std::vector<Box4> box;
  std::vector<std::uint32_t> count;
  explicit Bins(unsigned n) : nb(n), box(3 * static_cast<std::size_t>(n)), count(3 * static_cast<std::size_t>(n)) {}
  void clear() {
    std::fill(box.begin(), box.end(), Box4{});
    std::fill(count.begin(), count.end(), 0u);
  }
  /// Empties the bins and uses the first n (n <= the bins made) on each axis.
  void reset(unsigned n) {
    nb = n;
    std::fill(box.begin(), box.begin() + 3 * n, Box4{});
    std::fill(count.begin(), count.begin() + 3 * n, 0u);
  }
  void merge(const Bins& o) {
    for (std::size_t i = 0; i < box.size(); ++i) {
      box[i].extend(o.box[i]);
      count[i] += o.count[i];
    }
  }
};

/// Maps a centroid to its bin on each axis: (c - lo) * k, clamped to
/// [0, nb - 1] and truncated. A NaN goes to bin 0 (max(NaN, 0) is 0), a huge
/// k cannot overflow the conversion, and a flat axis (k = 0) is all bin 0.
struct Binner {
  f4 lo, k, last;
  Binner(const Box4& cbounds, unsigned nb) : lo(cbounds.lo) {
    const f4 extent = cbounds.hi - cbounds.lo;
    for (int a = 0; a < 4; ++a) k.set(a, a < 3 && extent[a] > 0 ? static_cast<float>(nb) / extent[a] : 0.0f);
    lo.set(3, 0.0f);
    last = f4::broadcast(static_cast<float>(nb - 1));
  }
  simd::vint<4> operator()(const f4& c) const {
    return simd::truncate(simd::min(simd::max((c - lo) * k, f4::broadcast(0.0f)), last));
  }
  void add(const Ref* refs, std::uint32_t begin, std::uint32_t end, Bins& bins) const {
    const unsigned nb = bins.nb;
    Box4* box = bins.box.data();
    std::uint32_t* count = bins.count.data();
    for (std::uint32_t i = begin; i < end; ++i) {
      const Ref& r = refs[i];
      const simd::vint<4> b = (*this)(r.c);
      for (unsigned a = 0; a < 3; ++a) {
        const unsigned j = a * nb + static_cast<unsigned>(b[static_cast<int>(a)]);
        box[j].extend(r.lo, r.hi);
        ++count[j];
      }
    }
  }
};

/// Which side of a split a reference goes to: bins [0, bin] of `axis` go
/// left. The same bin as Binner gives, computed on the one axis in scalars.
struct SideTest {
  float lo, k;
  unsigned nb, bin;
  int axis;
  SideTest(const Binner& b, int a, unsigned split_bin, unsigned bins)
      : lo(b.lo[a]), k(b.k[a]), nb(bins), bin(split_bin), axis(a) {}
  bool operator()(const Ref& x) const { return bin_index(x.c[axis], lo, k, nb) <= bin; }
};

struct Split {
  int axis = -1;
  unsigned bin = 0;  ///< References in bins [0, bin] go left.
  float cost = kInfinity;
  Box4 left, right;  ///< The children's boxes (from the bins).
};

/// The cheapest bin boundary over the three axes (axis -1: none, e.g. all
/// centroids equal), with the children's boxes.
/// The SAH's weight of `n` references: n, or the packs they fill (LeafRule).
float sah_count(std::uint32_t n, unsigned pack) {
  return static_cast<float>(pack ? (n + pack - 1) / pack : n);
}

Split best_split(const BuildConfig& config, const Box4& bounds, const Box4& cbounds, const Bins& bins,
                 std::vector<float>& right_area, std::vector<std::uint32_t>& right_count, unsigned pack) {
  Split best;
  const unsigned nb = bins.nb;
  const float inv_area = 1.0f / std::max(bounds.half_area(), 1e-30f);
  const f4 extent = cbounds.hi - cbounds.lo;
  for (unsigned a = 0; a < 3; ++a) {
    if (!(extent[static_cast<int>(a)] > 0)) continue;
    const Box4* ab = &bins.box[a * nb];
    const std::uint32_t* ac = &bins.count[a * nb];
    Box4 acc;
    std::uint32_t cnt = 0;
    for (unsigned b = nb - 1; b > 0; --b) {
      acc.extend(ab[b]);
      cnt += ac[b];
      right_area[b] = cnt ? acc.half_area() : 0.0f;
      right_count[b] = cnt;
    }
    acc = Box4{};
    cnt = 0;
    for (unsigned b = 0; b + 1 < nb; ++b) {
      acc.extend(ab[b]);
      cnt += ac[b];
      if (cnt == 0 || right_count[b + 1] == 0) continue;
      const float cost = config.cost_traversal +
                         config.cost_intersect * inv_area *
                             (acc.half_area() * sah_count(cnt, pack) + right_area[b + 1] * sah_count(right_count[b + 1], pack));
      if (cost < best.cost) {
        best.axis = static_cast<int>(a);
        best.bin = b;
        best.cost = cost;
      }
    }
  }
  if (best.axis >= 0) {
    const Box4* ab = &bins.box[static_cast<unsigned>(best.axis) * nb];
    for (unsigned b = 0; b < nb; ++b) (b <= best.bin ? best.left : best.right).extend(ab[b]);
  }
  return best;
}

/// Boxes of refs[begin, end) and of their centroids.
std::pair<Box4, Box4> range_bounds(const Ref* refs, std::uint32_t begin, std::uint32_t end) {
  Box4 b, c;
  for (std::uint32_t i = begin; i < end; ++i) {
    b.extend(refs[i].lo, refs[i].hi);
    c.extend(refs[i].c);
  }
  return {b, c};
}

/// Object median on the widest centroid axis, ties broken by primitive index
/// so that the order is unique: refs[begin, mid) <= refs[mid, end).
std::uint32_t median_split(Ref* refs, std::uint32_t begin, std::uint32_t end, const Box4& cbounds) {
  const f4 e = cbounds.hi - cbounds.lo;
  const int a = max_axis(Vec3{e[0], e[1], e[2]});
  const std::uint32_t mid = begin + (end - begin) / 2;
  std::nth_element(refs + begin, refs + mid, refs + end, [a](const Ref& x, const Ref& y) {
    const float cx = x.c[a], cy = y.c[a];
    return cx < cy || (cx == cy && x.id() < y.id());
  });
  return mid;
}

/// The fewest bins a node is binned with (the thesis's default, so its trees
/// keep every bin).
constexpr unsigned kFewBins = 8;

/// Builds the subtree of `root` (whose refs are [root.begin, root.end)) into
/// `nodes` (its root is nodes[0]), depth-first with an explicit stack, smaller
/// child first; the references are partitioned in place.
void build_subtree(Ref* refs, const Task& root, const BuildConfig& config, LeafRule rule, std::vector<BvhNode>& nodes,
                   unsigned& depth, std::size_t& leaves) {
  nodes.clear();
  nodes.reserve(2 * static_cast<std::size_t>(root.end - root.begin) - 1);
  depth = 0;
  leaves = 0;
  const unsigned nb = config.bins;
  Bins bins(nb);
  std::vector<float> right_area(nb);
  std::vector<std::uint32_t> right_count(nb);
  std::vector<Task> stack;
  stack.reserve(64);
  nodes.emplace_back();
  stack.push_back(root);
  stack.back().node = 0;
  while (!stack.empty()) {
    const Task task = stack.back();
    stack.pop_back();
    depth = std::max(depth, task.depth);
    BvhNode& node = nodes[task.node];
    node.bounds = task.bounds.bbox();
    const std::uint32_t count = task.end - task.begin;
    const bool may_leaf = count <= config.max_leaf;
    Split best;
    // A node of few references gains nothing from more bins than it has
    // references (at least kFewBins): fewer bins to clear and sweep.
    const unsigned node_bins = std::min(nb, std::max(kFewBins, count));
    const Binner binner(task.cbounds, node_bins);
    if (may_leaf && (!rule.pack || count == 1 || task.depth >= kSahDepthLimit)) {
      best.axis = -2;  // a leaf without looking for a split
    } else if (task.depth < kSahDepthLimit) {
      bins.reset(node_bins);
      binner.add(refs, task.begin, task.end, bins);
      best = best_split(config, task.bounds, task.cbounds, bins, right_area, right_count, rule.pack);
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
      // Hoare partition; the children's centroid boxes are gathered on the way.
      const SideTest left_of(binner, best.axis, best.bin, node_bins);
      Ref* lo = refs + task.begin;
      Ref* hi = refs + task.end;
      for (;;) {
        while (lo < hi && left_of(*lo)) l.cbounds.extend((lo++)->c);
        while (lo < hi && !left_of(hi[-1])) r.cbounds.extend((--hi)->c);
        if (lo == hi) break;
        --hi;
        std::swap(*lo, *hi);
        l.cbounds.extend((lo++)->c);
        r.cbounds.extend(hi->c);
      }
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
}

/// Nodes with more references than this are split by split_big_node, each
/// child a task of its own; smaller ones are whole subtrees, one task each.
constexpr std::uint32_t kSubtreeSize = kSubtreeRefs;  // parallel_build.h's, shared by every builder
/// References per chunk of a big node's binning and scatter (and of the
/// root's set-up pass).
constexpr std::uint32_t kChunk = kBuildChunk;

/// Splits one big node (more than kSubtreeSize references) into its two
/// children's tasks, over `threads` threads in kChunk chunks (BuildTasks'
/// wide splits pass all threads, its workers 1; in chunks, one thread ran
/// 2-5% faster than in one pass over the node with a single set of bins): binning, then a stable scatter from the node's array
/// (bufs[task.buf]) into the other one at the same positions, where the
/// children's references then stay (no copy back: the arrays swap roles at
/// each level). Each chunk's left and right counts, and so where it
/// scatters to, come from its own bins, so the split takes two passes over
/// the references: one that reads them and one that moves them. (The pass
/// that counted each chunk's sides, the scatter into tmp and the copy back
/// made four: builds are 1.01-1.04x faster at one thread and 1.03-1.16x at
/// two without them.) Every step gives the same result for any thread
/// count: bins are unions and sums, and a stable partition is unique.
std::pair<Task, Task> split_big_node(Ref* const* bufs, const Task& task, const BuildConfig& config, unsigned pack,
                                     unsigned threads) {
  const unsigned nb = config.bins;
  Ref* const src = bufs[task.buf];
  const std::uint32_t count = task.end - task.begin;
  const std::size_t chunks = (count + kChunk - 1) / kChunk;
  auto chunk_range = [&](std::size_t c) {
    const auto b = static_cast<std::uint32_t>(task.begin + c * kChunk);
    return std::pair<std::uint32_t, std::uint32_t>{b, std::min(b + kChunk, task.end)};
  };
  Task l{0, task.begin, 0, task.depth + 1, {}, {}, task.buf}, r{0, 0, task.end, task.depth + 1, {}, {}, task.buf};
  const Binner binner(task.cbounds, nb);
  Split best;
  std::vector<Bins> chunk_bins;
  if (task.depth < kSahDepthLimit) {
    chunk_bins.assign(chunks, Bins(nb));
    parallel_for(chunks, threads, [&](std::size_t c, unsigned) {
      const auto [b, e] = chunk_range(c);
      binner.add(src, b, e, chunk_bins[c]);
    });
    Bins all = chunk_bins[0];
    for (std::size_t c = 1; c < chunks; ++c) all.merge(chunk_bins[c]);
    std::vector<float> right_area(nb);
    std::vector<std::uint32_t> right_count(nb);
    best = best_split(config, task.bounds, task.cbounds, all, right_area, right_count, pack);
  }
  if (best.axis < 0) {
    l.end = r.begin = median_split(src, task.begin, task.end, task.cbounds);
    std::tie(l.bounds, l.cbounds) = range_bounds(src, l.begin, l.end);
    std::tie(r.bounds, r.cbounds) = range_bounds(src, r.begin, r.end);
    return {l, r};
  }
  // Where each chunk's two sides go: its left count is its bins' [0, bin]
  // on the split axis (Binner's own bin, which the scatter tests too).
  const auto axis = static_cast<unsigned>(best.axis);
  std::vector<std::uint32_t> left_at(chunks + 1), right_at(chunks);
  left_at[0] = task.begin;
  for (std::size_t c = 0; c < chunks; ++c) {
    const std::uint32_t* counts = &chunk_bins[c].count[axis * nb];
    left_at[c + 1] = left_at[c] + std::accumulate(counts, counts + best.bin + 1, 0u);
  }
  const std::uint32_t mid = left_at[chunks];
  for (std::size_t c = 0; c < chunks; ++c)
    right_at[c] = mid + static_cast<std::uint32_t>(c * kChunk) - (left_at[c] - task.begin);
  Ref* const dst = bufs[1 - task.buf];
  std::vector<Box4> lc(chunks), rc(chunks);
  std::vector<std::uint32_t> left_end(chunks);
  const auto split_bin = static_cast<int>(best.bin);
  parallel_for(chunks, threads, [&](std::size_t c, unsigned) {
    const auto [b, e] = chunk_range(c);
    std::uint32_t li = left_at[c], ri = right_at[c];
    Box4 lb, rb;
    for (std::uint32_t i = b; i < e; ++i) {
      const Ref& x = src[i];
      if (binner(x.c)[static_cast<int>(axis)] <= split_bin) {
        lb.extend(x.c);
        dst[li++] = x;
      } else {
        rb.extend(x.c);
        dst[ri++] = x;
      }
    }
    lc[c] = lb;
    rc[c] = rb;
    left_end[c] = li;
  });
  for (std::size_t c = 0; c < chunks; ++c) {
    ATRACER_CHECK(left_end[c] == left_at[c + 1], "binned and scattered left counts differ");
    l.cbounds.extend(lc[c]);
    r.cbounds.extend(rc[c]);
  }
  l.end = r.begin = mid;
  l.buf = r.buf = 1 - task.buf;
  l.bounds = best.left;
  r.bounds = best.right;
  return {l, r};
}

/// The scheduler (build_tasks.h): a split leaves nothing for the layout
/// but its task's bounds.
struct NoSplit {};
using Tasks = BuildTasks<Task, NoSplit, BuiltSubtree<BvhNode>>;

}  // namespace

void build_binned_sah(std::span<const PrimRef> prims, const BuildConfig& config, BinaryTree& out,
                      BuildScratch* scratch, LeafRule leaf) {
  config.validate();
  const std::size_t n = prims.size();
  ATRACER_CHECK(n < 0x7f800000u, "too many primitives for 32-bit references");
  out.nodes.clear();
  out.prim_ids.resize(n);
  out.depth = 0;
  out.leaves = 0;
  if (n == 0) return;
  out.nodes.reserve(2 * n - 1);
  const unsigned threads = std::max(1u, config.threads);

  // The references in the builder's own layout, and the root's boxes.
  BuildScratch local;
  BuildScratch& mem = scratch ? *scratch : local;
  Ref* const refs = BuildScratch::room<Ref>(mem.refs, n);
  Ref* bufs[2] = {refs, nullptr};  // the first phase's two arrays (tmp: see split_big_node)
  const std::size_t root_chunks = (n + kChunk - 1) / kChunk;
  std::vector<std::pair<Box4, Box4>> root_parts(root_chunks);
  parallel_for(root_chunks, n > kChunk ? threads : 1, [&](std::size_t c, unsigned) {
    const std::size_t b = c * kChunk, e = std::min(n, b + kChunk);
    for (std::size_t i = b; i < e; ++i) {
      const PrimRef& p = prims[i];
      Ref& r = refs[i];
      r.lo = f4::load(&p.bounds.lo.x);  // lo.x..z, hi.x: lane 3 is replaced by the index
      r.lo.set(3, std::bit_cast<float>(static_cast<std::uint32_t>(i)));
      r.hi = f4::load(&p.bounds.hi.x);  // hi.x..z, centroid.x
      r.hi.set(3, 0.0f);
      for (int a = 0; a < 3; ++a) r.c.set(a, p.centroid[static_cast<std::size_t>(a)]);
      r.c.set(3, 0.0f);
    }
    std::tie(root_parts[c].first, root_parts[c].second) = range_bounds(refs, static_cast<std::uint32_t>(b),
                                                                       static_cast<std::uint32_t>(e));
  });
  Task root{0, 0, static_cast<std::uint32_t>(n), 1, {}, {}};
  for (const auto& [b, c] : root_parts) {
    root.bounds.extend(b);
    root.cbounds.extend(c);
  }

  // The nodes as tasks (see BuildTasks): a node of more than kSubtreeSize
  // references is split, its children becoming tasks, with its passes on all
  // threads while it holds most of the references; a smaller one is a whole
  // subtree, built by one thread into nodes of its own in whichever array
  // holds its references, which then gives its leaf order.
  if (n > kSubtreeSize) bufs[1] = BuildScratch::room<Ref>(mem.tmp, n);
  Tasks tasks(root);
  tasks.run(
      threads, [](const Task& t) { return std::size_t{t.end - t.begin}; },
      [](const Task& t) { return t.end - t.begin > kSubtreeSize; }, [](const Task& t) { return std::size_t{t.end - t.begin}; },
      [&](const Task& t, unsigned th, std::vector<Task>& kids) {
        auto [l, r] = split_big_node(bufs, t, config, leaf.pack, th);
        ATRACER_CHECK(l.end > t.begin && l.end < t.end, "split produced an empty child");
        kids.push_back(l);
        kids.push_back(r);
        return NoSplit{};
      },
      [&](const Task& t, BuiltSubtree<BvhNode>& built) {
        Ref* const src = bufs[t.buf];
        build_subtree(src, t, config, leaf, built.nodes, built.depth, built.leaves);
        for (std::uint32_t k = t.begin; k < t.end; ++k) out.prim_ids[k] = src[k].id();
      });

  // The layout (BuildTasks::lay_out): the split nodes breadth-first, each
  // one's children the next two nodes, then the subtrees appended (each
  // one's root takes the slot its parent reserved).
  out.nodes.emplace_back();
  tasks.lay_out(
      [&](const Tasks::Record& rec, std::uint32_t first) {
        out.depth = std::max(out.depth, rec.task.depth);
        out.nodes.resize(first + 2);
        BvhNode& node = out.nodes[rec.node];
        node.bounds = rec.task.bounds.bbox();
        node.first = first;
        node.count = 0;
      },
      [&](const Tasks::Record& rec) {
        append_subtree(out.nodes, rec.node, rec.built.nodes, [](BvhNode node, std::uint32_t base) {
          if (!node.is_leaf()) node.first += base;
          return node;
        });
        out.depth = std::max(out.depth, rec.built.depth);
        out.leaves += rec.built.leaves;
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
