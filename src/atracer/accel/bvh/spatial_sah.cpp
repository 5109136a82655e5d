// The split BVH (spatial_sah.h): the nodes as tasks of the one scheduler
// (build_tasks.h), each split by the binned object SAH or a spatial split
// (spatial_bins.h), with a budget of added references a node hands on to
// its children.
#include "atracer/accel/bvh/spatial_sah.h"

#include <algorithm>
#include <vector>

#include "atracer/accel/bvh/sah_bins.h"
#include "atracer/accel/bvh/spatial_bins.h"
#include "atracer/accel/common/build_tasks.h"
#include "atracer/util/aligned.h"
#include "atracer/util/error.h"

namespace atracer {
namespace {

using sah::Box4;
using sah::f4;
using sah::Ref;

/// A node to be built: its references (boxes of the parts of their
/// triangles inside it), its depth, and the references its subtree may add
/// (its share of kSpatialBudget).
struct Task {
  std::vector<Ref> refs;
  std::uint32_t depth = 1;
  std::size_t budget = 0;
};

/// A subtree built by one thread: its nodes (its root local node 0; a leaf's
/// `first` into its own prim_ids) and leaf order.
struct Subtree {
  std::vector<BvhNode> nodes;
  std::vector<std::uint32_t> prim_ids;
  unsigned depth = 0;
  std::size_t leaves = 0;
};

/// What every node's split reads.
struct Context {
  std::span<const Triangle> tris;
  const BuildConfig& config;
  LeafRule leaf;
  float root_area;  ///< The root box's half area (the overlap test's scale).
};

/// One node: false where it is a leaf; else its children's tasks in `left`
/// and `right` (their references, and the budget left after this split
/// shared by their reference counts, so that a subtree's tree depends on
/// nothing outside it). `bounds`: the node's box.
bool split_node(const Context& cx, Task& task, Box4& bounds, Task& left, Task& right, unsigned threads = 1) {
  std::vector<Ref>& refs = task.refs;
  const auto count = static_cast<std::uint32_t>(refs.size());
  const unsigned pack = cx.leaf.pack;
  // The passes over the references, in kBuildChunk chunks on `threads`
  // threads where there are several (BuildTasks' wide splits), each merged
  // in chunk order: unions and sums, the same as one pass.
  const bool wide = threads > 1 && count > kBuildChunk;
  const std::pair<Box4, Box4> boxes =
      wide ? reduce_build_chunks(
                 0, count, threads, std::pair<Box4, Box4>{},
                 [&](std::uint32_t b, std::uint32_t e) { return sah::range_bounds(refs.data(), b, e); },
                 [](std::pair<Box4, Box4>& acc, const std::pair<Box4, Box4>& p) {
                   acc.first.extend(p.first);
                   acc.second.extend(p.second);
                 })
           : sah::range_bounds(refs.data(), 0, count);
  bounds = boxes.first;
  const Box4& cbounds = boxes.second;
  const bool may_leaf = count <= cx.config.max_leaf;
  // Past the SAH depth limit a node is a leaf, whatever its count: a spatial
  // split's references could otherwise be median-split without end.
  if (task.depth >= kSahDepthLimit || (may_leaf && (!pack || count == 1))) return false;
  const unsigned nb = cx.config.bins;
  const unsigned node_bins = std::min(nb, std::max(8u, count));
  const sah::Binner binner(cbounds, node_bins);
  sah::Bins bins(node_bins);
  sah::SweepScratch sweep(node_bins);
  if (wide) {
    std::vector<sah::Bins> parts((count + kBuildChunk - 1) / kBuildChunk, sah::Bins(node_bins));
    for_build_chunks(0, count, threads, [&](std::size_t c, std::uint32_t b, std::uint32_t e) { binner.add(refs.data(), b, e, parts[c]); });
    for (const sah::Bins& p : parts) bins.merge(p);
  } else {
    binner.add(refs.data(), 0, count, bins);
  }
  const sah::Split object = sah::best_split(cx.config, bounds, cbounds, bins, sweep, pack);
  sah::SpatialSplit spatial;
  if (task.budget > 0 && object.axis >= 0) {
    const Box4 overlap{simd::max(object.left.lo, object.right.lo), simd::min(object.left.hi, object.right.hi)};
    if (!sah::is_empty(overlap) && overlap.half_area() > kSpatialAlpha * cx.root_area)
      spatial = sah::best_spatial(cx.tris, refs, bounds, cx.config, pack, wide ? threads : 1);
  } else if (task.budget > 0 && object.axis < 0 && count > 1) {
    spatial = sah::best_spatial(cx.tris, refs, bounds, cx.config, pack, wide ? threads : 1);
  }
  const float split_cost = std::min(object.cost, spatial.cost);
  if (may_leaf && cx.config.cost_intersect * sah::sah_count(count, pack) <= split_cost) return false;
  std::vector<Ref>& l = left.refs;
  std::vector<Ref>& r = right.refs;
  l.clear();
  r.clear();
  std::size_t added = 0;
  if (spatial.axis >= 0 && spatial.cost < object.cost) {
    const int a = spatial.axis;
    // Room for every reference on both sides (a few nodes split so; the
    // vectors' growth by doubling was a tenth of the build in copies).
    l.reserve(count);
    r.reserve(count);
    for (const Ref& x : refs) {
      if (x.hi[a] <= spatial.plane) {
        l.push_back(x);
      } else if (x.lo[a] >= spatial.plane) {
        r.push_back(x);
      } else {
        Box4 lp, rp;
        sah::split_parts(sah::Corners(cx.tris[x.id()]), Box4{x.lo, x.hi}, a, spatial.plane, lp, rp);
        if (!sah::is_empty(lp)) l.emplace_back().set(lp.bbox(), x.id());
        if (!sah::is_empty(rp)) r.emplace_back().set(rp.bbox(), x.id());
      }
    }
    const std::size_t sides = l.size() + r.size();
    added = sides > count ? sides - count : 0;
    if (l.empty() || r.empty() || added > task.budget) {
      // Not taken: their memory too (the reserves above would otherwise stay).
      std::vector<Ref>().swap(l);
      std::vector<Ref>().swap(r);
      added = 0;
    }
  }
  if (l.empty() && object.axis >= 0) {
    const sah::SideTest left_of(binner, object.axis, object.bin);
    std::size_t n_left = 0;
    for (const Ref& x : refs) n_left += left_of(x) ? 1 : 0;
    l.reserve(n_left);
    r.reserve(count - n_left);
    for (const Ref& x : refs) (left_of(x) ? l : r).push_back(x);
  }
  if (l.empty() || r.empty()) {
    // Coincident centroids, or no split: the object median (ties by id).
    l.clear();
    r.clear();
    const f4 e = cbounds.hi - cbounds.lo;
    const int a = max_axis(Vec3{e[0], e[1], e[2]});
    std::sort(refs.begin(), refs.end(), [a](const Ref& x, const Ref& y) {
      const float cx0 = sah::centre(x)[a], cy0 = sah::centre(y)[a];
      return cx0 < cy0 || (cx0 == cy0 && x.id() < y.id());
    });
    l.assign(refs.begin(), refs.begin() + count / 2);
    r.assign(refs.begin() + count / 2, refs.end());
  }
  std::vector<Ref>().swap(refs);
  const std::size_t left_budget = task.budget - added;
  left.depth = right.depth = task.depth + 1;
  left.budget = left_budget * l.size() / (l.size() + r.size());
  right.budget = left_budget - left.budget;
  return true;
}

/// The subtree of `root` into `out`, depth first, on this thread.
void build_subtree(const Context& cx, Task root, Subtree& out) {
  std::vector<std::pair<Task, std::uint32_t>> stack;  // a task and its node
  out.nodes.emplace_back();
  stack.emplace_back(std::move(root), 0u);
  while (!stack.empty()) {
    auto [task, node] = std::move(stack.back());
    stack.pop_back();
    out.depth = std::max(out.depth, task.depth);
    Box4 bounds;
    Task l, r;
    const bool split = split_node(cx, task, bounds, l, r);
    BvhNode& n = out.nodes[node];
    n.bounds = bounds.bbox();
    if (!split) {
      n.first = static_cast<std::uint32_t>(out.prim_ids.size());
      n.count = static_cast<std::uint32_t>(task.refs.size());
      for (const Ref& x : task.refs) out.prim_ids.push_back(x.id());
      ++out.leaves;
      continue;
    }
    const auto first = static_cast<std::uint32_t>(out.nodes.size());
    n.first = first;
    n.count = 0;
    out.nodes.emplace_back();
    out.nodes.emplace_back();
    // Smaller child on the stack's top, as build_binned_sah.
    if (l.refs.size() < r.refs.size()) {
      stack.emplace_back(std::move(r), first + 1);
      stack.emplace_back(std::move(l), first);
    } else {
      stack.emplace_back(std::move(l), first);
      stack.emplace_back(std::move(r), first + 1);
    }
  }
}

using Tasks = BuildTasks<Task, BBox, Subtree>;

}  // namespace

void build_spatial_sah(std::span<const Triangle> tris, const BuildConfig& config, BinaryTree& out, LeafRule leaf) {
  config.validate();
  const std::size_t n = tris.size();
  ATRACER_CHECK(n < 0x7f800000u, "too many primitives for 32-bit references");
  out.nodes.clear();
  out.prim_ids.clear();
  out.depth = 0;
  out.leaves = 0;
  if (n == 0) return;
  const unsigned threads = std::max(1u, config.threads);
  Task root{std::vector<Ref>(n), 1, spatial_reference_limit(n) - n};
  parallel_chunks(n, threads, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) root.refs[i].set(conservative_bounds(tris[i]), static_cast<std::uint32_t>(i));
  });
  Box4 root_box;
  for (const Ref& r : root.refs) root_box.extend(r.lo, r.hi);
  const Context cx{tris, config, leaf, root_box.half_area()};
  reserve_huge(out.prim_ids, spatial_reference_limit(n));
  reserve_huge(out.nodes, 2 * spatial_reference_limit(n));

  // The nodes as tasks (build_tasks.h): a node of more than kSubtreeRefs
  // references is split on its own, its children becoming tasks; a smaller
  // one is a subtree built whole by one thread. The wide phase splits the
  // top nodes with their binning passes on every thread (split_node); the
  // partition stays serial. Each task's tree depends on its references and
  // budget alone, so the tree is the same on any thread count.
  Tasks tasks(std::move(root));
  tasks.run(
      threads, [](const Task& t) { return t.refs.size(); },
      [](const Task& t) { return t.refs.size() > kSubtreeRefs && t.depth + 1 < kSahDepthLimit; },
      [](const Task& t) { return t.refs.size(); },
      [&](Task& t, unsigned th, std::vector<Task>& kids) {
        Box4 bounds;
        Task l, r;
        ATRACER_CHECK(split_node(cx, t, bounds, l, r, th), "a node of more than kSubtreeRefs references must split");
        kids.push_back(std::move(l));
        kids.push_back(std::move(r));
        return bounds.bbox();
      },
      [&](Task& t, Subtree& built) { build_subtree(cx, std::move(t), built); });

  // The layout (BuildTasks::lay_out): the split nodes breadth-first, each
  // one's children the next two nodes, then each subtree appended (its root
  // in the slot its parent reserved, its leaves' ranges moved past the leaf
  // order so far).
  out.nodes.emplace_back();
  tasks.lay_out(
      [&](const Tasks::Record& rec, std::uint32_t first) { lay_out_split_node(out, rec.node, first, *rec.split, rec.task.depth); },
      [&](const Tasks::Record& rec) {
        const auto prim_base = static_cast<std::uint32_t>(out.prim_ids.size());
        out.prim_ids.insert(out.prim_ids.end(), rec.built.prim_ids.begin(), rec.built.prim_ids.end());
        append_subtree(out.nodes, rec.node, rec.built.nodes, [prim_base](BvhNode node, std::uint32_t base) {
          node.first += node.is_leaf() ? prim_base : base;
          return node;
        });
        out.depth = std::max(out.depth, rec.built.depth);
        out.leaves += rec.built.leaves;
      });
  ATRACER_CHECK(out.depth <= kBinaryStackSize, "tree deeper than the traversal stack");
}

}  // namespace atracer
