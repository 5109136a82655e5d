#include "atracer/accel/sbih/four_way_sah.h"

#include <algorithm>
#include <numeric>
#include <string>
#include <type_traits>

#include "atracer/accel/common/binning.h"
#include "atracer/accel/common/build_tasks.h"
#include "atracer/accel/common/parallel_build.h"
#include "atracer/accel/sbih/four_way_planes.h"
#include "atracer/util/error.h"
#include "atracer/util/force_inline.h"

namespace atracer {
namespace {

using four_way::Bin;
using four_way::Choice;
using four_way::Scratch;
using four_way::choose;
using four_way::choose_binary;
using four_way::clipped_rule;
using four_way::is_wide;
using four_way::wide_rule;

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

/// The stable partition of a big task (more than kSubtreeRefs references) for a width known at run time.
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
/// [cut[g], cut[g + 1]).
struct FourSplit {
  BBox bounds;
  BBox region;  ///< The task's region (see Task), which its children's are clipped from.
  bool leaf = false;
  int axis = -1;
  std::uint32_t cut[kMaxIntervalWidth + 1] = {};
};

/// The bounds of task t's references and, when t has more than max_leaf,
/// its split. Big (a task of build_tasks.h): every pass in chunks on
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

/// Writes nodes[node]: a leaf, or an inner node whose `width` children are
/// nodes first to first + width - 1.
template <class Nodes>
void write_four(Nodes& nodes, std::uint32_t node, const Task& t, const FourSplit& split, std::uint32_t first,
                std::size_t& leaves) {
  FourWayNode& n = nodes[node];
  n.bounds = split.bounds;
  if (split.leaf) {
    n.first = t.begin;
    n.count = t.end - t.begin;
    n.axis = -1;
    ++leaves;
    return;
  }
  n.child = first;
  n.axis = split.axis;
  n.count = 0;
}

/// Calls child(task) for an inner node's children 0 to width - 1 (their node
/// left 0, for the caller to number).
template <class Child>
void child_tasks(const Task& t, const FourSplit& split, unsigned width, Child&& child) {
  if (split.leaf) return;
  for (unsigned g = 0; g < width; ++g) {
    ATRACER_CHECK(split.cut[g + 1] - split.cut[g] < t.end - t.begin, "interval split made no progress");
    child(Task{0, split.cut[g], split.cut[g + 1], t.depth + 1, split.region, split.axis});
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
    const auto first = static_cast<std::uint32_t>(nodes.size());
    write_four(nodes, t.node, t, split, first, leaves);
    if (split.leaf) continue;
    nodes.resize(first + width);
    const std::size_t top = stack.size();
    child_tasks(t, split, width, [&](Task c) {
      c.node = first + static_cast<std::uint32_t>(stack.size() - top);
      stack.push_back(c);
    });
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
  reserve_huge(out.prim_ids, n);
  out.prim_ids.resize(n);
  std::iota(out.prim_ids.begin(), out.prim_ids.end(), 0u);
  out.depth = 0;
  out.leaves = 0;
  if (n == 0) return;
  reserve_huge(out.nodes, width * (n / std::max(1u, config.max_leaf) + 1) + 1);
  const unsigned nb = config.bins, threads = std::max(1u, config.threads);
  std::uint32_t* ids = out.prim_ids.data();
  const std::uint32_t big = std::max(kSubtreeRefs, config.max_leaf);

  // The nodes as tasks (build_tasks.h): a node of more than `big` references
  // is split, its children becoming tasks; a smaller one is a subtree built
  // by one thread into nodes of its own, appended in the layout's order (its
  // root takes the slot its parent reserved).
  // Not zeroed: a big node's partition writes its part before reading it.
  std::uint32_t* const tmp = n > big ? reinterpret_cast<std::uint32_t*>(out.tmp.room(n * sizeof(std::uint32_t))) : nullptr;
  using Tasks = BuildTasks<Task, FourSplit, BuiltSubtree<FourWayNode>>;
  auto refs_of = [](const Task& t) { return std::size_t{t.end - t.begin}; };
  Tasks tasks(Task{0, 0, static_cast<std::uint32_t>(n), 1, BBox{}, -1});
  tasks.run(
      threads, refs_of, [&](const Task& t) { return t.end - t.begin > big; }, refs_of,
      [&](const Task& t, unsigned th, std::vector<Task>& kids) {
        Scratch scratch(nb, wide_rule(config));
        FourSplit split = split_four<true>(refs, ids, t, config, width, scratch, th, tmp + t.begin);
        child_tasks(t, split, width, [&](const Task& c) { kids.push_back(c); });
        return split;
      },
      [&](const Task& t, BuiltSubtree<FourWayNode>& b) { build_subtree(refs, ids, t, config, width, b.nodes, b.depth, b.leaves); });
  out.nodes.emplace_back();
  tasks.lay_out(
      [&](const Tasks::Record& rec, std::uint32_t first) {
        out.depth = std::max(out.depth, rec.task.depth);
        out.nodes.resize(first + rec.kids.size());
        write_four(out.nodes, rec.node, rec.task, *rec.split, first, out.leaves);
      },
      [&](const Tasks::Record& rec) {
        append_subtree(out.nodes, rec.node, rec.built.nodes, [](FourWayNode node, std::uint32_t base) {
          if (!node.is_leaf()) node.child += base;
          return node;
        });
        out.depth = std::max(out.depth, rec.built.depth);
        out.leaves += rec.built.leaves;
      });
}

}  // namespace atracer
