#include "atracer/accel/kdtree/kdtree_builder.h"

#include <algorithm>
#include <utility>

#include "atracer/accel/common/binning.h"
#include "atracer/accel/common/build_tasks.h"
#include "atracer/accel/common/parallel_build.h"
#include "atracer/core/ray.h"
#include "atracer/util/parallel.h"

namespace atracer {

namespace {

struct Ref {
  std::uint32_t id;
  BBox bounds;  ///< The triangle's box clipped to the node's box.
};

BBox intersect_boxes(const BBox& a, const BBox& b) { return {max(a.lo, b.lo), min(a.hi, b.hi)}; }

struct KdTask {
  BBox box;
  std::vector<Ref> refs;
  unsigned depth = 0;
};

/// A node's fate: a leaf over refs, or a plane and its two children's tasks.
struct KdSplit {
  bool leaf = true;
  int axis = 0;
  float plane = 0;
  KdTask below, above;
};

/// The best plane over all axes by binned SAH over the node's box, or a leaf
/// where none beats intersecting every reference. A reference starting in
/// bin b counts left of planes above b, ending in bin b right of planes below
/// b + 1.
/// `starts` and `ends`: room for config.bins counts.
KdSplit split_kd(const KdTask& t, const BuildConfig& config, unsigned max_depth, std::vector<std::uint32_t>& starts,
                 std::vector<std::uint32_t>& ends) {
  const unsigned nb = config.bins;
  const auto count = static_cast<std::uint32_t>(t.refs.size());
  int best_axis = -1;
  float best_plane = 0, best_cost = kInfinity;
  const float area = t.box.half_area();
  if (count > config.max_leaf && t.depth < max_depth && area > 0) {
    for (int a = 0; a < 3; ++a) {
      const float lo = t.box.lo[a], ext = t.box.hi[a] - lo;
      if (!(ext > 0)) continue;
      const float k = static_cast<float>(nb) / ext;
      std::fill(starts.begin(), starts.end(), 0u);
      std::fill(ends.begin(), ends.end(), 0u);
      for (const Ref& r : t.refs) {
        ++starts[bin_index(r.bounds.lo[a], lo, k, nb)];
        ++ends[bin_index(r.bounds.hi[a], lo, k, nb)];
      }
      std::uint32_t n_left = 0, n_right = count;
      const Vec3 e = t.box.extent();
      const int a1 = (a + 1) % 3, a2 = (a + 2) % 3;
      for (unsigned i = 1; i < nb; ++i) {
        n_left += starts[i - 1];
        n_right -= ends[i - 1];
        const float plane = lo + ext * static_cast<float>(i) / static_cast<float>(nb);
        const float wl = plane - lo, wr = t.box.hi[a] - plane;
        const float cross_area = e[a1] * e[a2];
        const float al = wl * (e[a1] + e[a2]) + cross_area, ar = wr * (e[a1] + e[a2]) + cross_area;
        float cost = config.cost_traversal +
                     config.cost_intersect * (al * static_cast<float>(n_left) + ar * static_cast<float>(n_right)) / area;
        if (n_left == 0 || n_right == 0) cost *= 0.8f;  // Wald-Havran bonus for cutting off empty space
        if (cost < best_cost) { best_cost = cost; best_axis = a; best_plane = plane; }
      }
    }
  }
  KdSplit out;
  if (best_axis < 0 || best_cost >= config.cost_intersect * static_cast<float>(count)) return out;
  const int a = best_axis;
  out.leaf = false;
  out.axis = a;
  out.plane = best_plane;
  out.below = {t.box, {}, t.depth + 1};
  out.above = {t.box, {}, t.depth + 1};
  out.below.box.hi[a] = best_plane;
  out.above.box.lo[a] = best_plane;
  auto below = [&](const Ref& r) {
    return r.bounds.lo[a] < best_plane || (r.bounds.lo[a] == best_plane && r.bounds.hi[a] == best_plane);  // planar on the plane: below
  };
  auto above = [&](const Ref& r) { return r.bounds.hi[a] > best_plane; };
  // The sides' sizes first: vectors grown by push_back copied and faulted in
  // their memory again at each doubling (a quarter of a build's time).
  std::size_t n_below = 0, n_above = 0;
  for (const Ref& r : t.refs) {
    n_below += below(r) ? 1 : 0;
    n_above += above(r) ? 1 : 0;
  }
  out.below.refs.reserve(n_below);
  out.above.refs.reserve(n_above);
  for (const Ref& r : t.refs) {
    if (below(r)) out.below.refs.push_back({r.id, intersect_boxes(r.bounds, out.below.box)});
    if (above(r)) out.above.refs.push_back({r.id, intersect_boxes(r.bounds, out.above.box)});
  }
  return out;
}

/// A subtree built by one task: nodes in depth-first order (below = next
/// node, above = `index`, both local), a leaf's `index` its first reference
/// in `ids`.
struct KdSubtree {
  std::vector<KdBuildNode> nodes;
  std::vector<std::uint32_t> ids;
  unsigned depth = 0;
};

void build_kd_subtree(KdTask root, const BuildConfig& config, unsigned max_depth, KdSubtree& out) {
  struct Entry { KdTask task; std::int64_t patch; };
  std::vector<std::uint32_t> starts(config.bins), ends(config.bins);
  std::vector<Entry> stack;
  stack.push_back({std::move(root), -1});
  while (!stack.empty()) {
    Entry e = std::move(stack.back());
    stack.pop_back();
    const auto index = static_cast<std::uint32_t>(out.nodes.size());
    out.nodes.emplace_back();
    if (e.patch >= 0) out.nodes[static_cast<std::size_t>(e.patch)].index = index;
    out.depth = std::max(out.depth, e.task.depth);
    KdSplit split = split_kd(e.task, config, max_depth, starts, ends);
    KdBuildNode& node = out.nodes[index];
    if (split.leaf) {
      node.index = static_cast<std::uint32_t>(out.ids.size());
      node.count = static_cast<std::uint32_t>(e.task.refs.size());
      for (const Ref& r : e.task.refs) out.ids.push_back(r.id);
      continue;
    }
    node.axis = static_cast<std::uint32_t>(split.axis);
    node.plane = split.plane;
    e.task.refs = {};  // its memory, before the children's grows
    stack.push_back({std::move(split.above), static_cast<std::int64_t>(index)});
    stack.push_back({std::move(split.below), -1});  // processed next: it becomes node index + 1
  }
}

}  // namespace

void build_kdtree(std::span<const PrimRef> refs, const BBox& box, const BuildConfig& config, unsigned max_depth, unsigned threads,
                  KdBuildTree& out) {
  out.nodes.clear();
  out.ids.clear();
  out.depth = 0;
  const auto n = static_cast<std::uint32_t>(refs.size());
  KdTask root{box, std::vector<Ref>(n), 1};
  parallel_chunks(n, threads, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) root.refs[i] = {static_cast<std::uint32_t>(i), refs[i].bounds};
  });
  // The nodes as tasks (build_tasks.h): a node of more than `big` references
  // is split (on one thread: split_kd has no chunked passes), its children
  // becoming tasks; a smaller one is a subtree built by one thread. The
  // layout numbers them breadth-first into a top tree.
  struct Top {
    enum Kind { kInner, kLeaf, kSubtree } kind = kInner;
    int axis = 0;
    float plane = 0;
    std::uint32_t below = 0, above = 0;  ///< Inner: the children's entries.
    const KdTask* leaf = nullptr;        ///< A leaf's task (its references).
    const KdSubtree* sub = nullptr;      ///< A subtree's nodes.
  };
  const std::uint32_t big = std::max(kSubtreeRefs, config.max_leaf);
  using Tasks = BuildTasks<KdTask, KdSplit, KdSubtree>;
  Tasks tasks(std::move(root));
  tasks.run(
      threads, [](const KdTask& t) { return t.refs.size(); }, [&](const KdTask& t) { return t.refs.size() > big; },
      [](const KdTask&) { return std::size_t{0}; },
      [&](KdTask& t, unsigned, std::vector<KdTask>& kids) {
        std::vector<std::uint32_t> starts(config.bins), ends(config.bins);
        KdSplit split = split_kd(t, config, max_depth, starts, ends);
        if (!split.leaf) {
          t.refs = {};  // its memory, before the children's grows
          kids.push_back(std::move(split.below));
          kids.push_back(std::move(split.above));
        }
        return split;
      },
      [&](KdTask& t, KdSubtree& sub) { build_kd_subtree(std::move(t), config, max_depth, sub); });
  std::vector<Top> top(1);
  tasks.lay_out(
      [&](const Tasks::Record& rec, std::uint32_t first) {
        out.depth = std::max(out.depth, rec.task.depth);
        top.resize(first + rec.kids.size());
        Top& node = top[rec.node];
        if (rec.split->leaf) {
          node.kind = Top::kLeaf;
          node.leaf = &rec.task;
          return;
        }
        node.axis = rec.split->axis;
        node.plane = rec.split->plane;
        node.below = first;
        node.above = first + 1;
      },
      [&](const Tasks::Record& rec) {
        top[rec.node].kind = Top::kSubtree;
        top[rec.node].sub = &rec.built;
      });

  // The nodes in depth-first order (below = the next node).
  struct Emit { std::uint32_t top; std::int64_t patch; };
  std::vector<Emit> stack{{0, -1}};
  while (!stack.empty()) {
    const Emit e = stack.back();
    stack.pop_back();
    const auto index = static_cast<std::uint32_t>(out.nodes.size());
    if (e.patch >= 0) out.nodes[static_cast<std::size_t>(e.patch)].index = index;
    const Top& node = top[e.top];
    if (node.kind == Top::kInner) {
      out.nodes.push_back({static_cast<std::uint32_t>(node.axis), 0, 0, node.plane});
      stack.push_back({node.above, static_cast<std::int64_t>(index)});
      stack.push_back({node.below, -1});
    } else if (node.kind == Top::kLeaf) {
      const std::vector<Ref>& leaf = node.leaf->refs;
      out.nodes.push_back({KdBuildNode::kLeaf, static_cast<std::uint32_t>(out.ids.size()), static_cast<std::uint32_t>(leaf.size()), 0.0f});
      for (const Ref& r : leaf) out.ids.push_back(r.id);
    } else {
      const KdSubtree& sub = *node.sub;
      const auto base = static_cast<std::uint32_t>(out.ids.size());
      for (KdBuildNode k : sub.nodes) {
        k.index += k.is_leaf() ? base : index;
        out.nodes.push_back(k);
      }
      out.ids.insert(out.ids.end(), sub.ids.begin(), sub.ids.end());
      out.depth = std::max(out.depth, sub.depth);
    }
  }
}

}  // namespace atracer
