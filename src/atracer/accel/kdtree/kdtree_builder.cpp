#include "atracer/accel/kdtree/kdtree_builder.h"

#include <algorithm>
#include <utility>

#include "atracer/accel/common/binning.h"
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
  std::uint32_t id = 0;  ///< Phase 1: the task's entry in the top tree.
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
  out.below = {t.box, {}, t.depth + 1, 0};
  out.above = {t.box, {}, t.depth + 1, 0};
  out.below.box.hi[a] = best_plane;
  out.above.box.lo[a] = best_plane;
  for (const Ref& r : t.refs) {
    const bool planar_on = r.bounds.lo[a] == best_plane && r.bounds.hi[a] == best_plane;
    if (r.bounds.lo[a] < best_plane || planar_on) out.below.refs.push_back({r.id, intersect_boxes(r.bounds, out.below.box)});
    if (r.bounds.hi[a] > best_plane) out.above.refs.push_back({r.id, intersect_boxes(r.bounds, out.above.box)});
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
  KdTask root{box, std::vector<Ref>(n), 1, 0};
  parallel_chunks(n, threads, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) root.refs[i] = {static_cast<std::uint32_t>(i), refs[i].bounds};
  });
  // Phase 1 (parallel_build.h): the big nodes, a level at a time, into a top
  // tree; phase 2: the subtrees, one task each.
  struct Top {
    enum Kind { kInner, kLeaf, kSubtree } kind = kInner;
    int axis = 0;
    float plane = 0;
    std::uint32_t below = 0, above = 0;  ///< Inner: the children's entries; subtree: its index.
    std::vector<std::uint32_t> ids;      ///< A leaf's references.
  };
  std::vector<Top> top(1);
  std::vector<KdTask> subtrees;
  const std::uint32_t big = std::max(kSubtreeRefs, config.max_leaf);
  split_big_tasks(
      std::move(root), [&](const KdTask& t) { return t.refs.size() > big; },
      [](const KdTask&) { return std::size_t{0}; },  // split_kd has no chunked passes: a level's tasks run one per thread
      threads, subtrees,
      [&](const KdTask& t, unsigned) {
        std::vector<std::uint32_t> starts(config.bins), ends(config.bins);
        return split_kd(t, config, max_depth, starts, ends);
      },
      [&](const KdTask& t, KdSplit split, std::vector<KdTask>& next) {
        out.depth = std::max(out.depth, t.depth);
        if (split.leaf) {
          top[t.id].kind = Top::kLeaf;
          for (const Ref& r : t.refs) top[t.id].ids.push_back(r.id);
          return;
        }
        const auto below = static_cast<std::uint32_t>(top.size());
        top[t.id].axis = split.axis;
        top[t.id].plane = split.plane;
        top[t.id].below = below;
        top[t.id].above = below + 1;
        top.resize(top.size() + 2);
        split.below.id = below;
        split.above.id = below + 1;
        next.push_back(std::move(split.below));
        next.push_back(std::move(split.above));
      });
  std::vector<KdSubtree> built(subtrees.size());
  for (std::size_t i = 0; i < subtrees.size(); ++i) {
    top[subtrees[i].id].kind = Top::kSubtree;
    top[subtrees[i].id].below = static_cast<std::uint32_t>(i);
  }
  build_subtrees(subtrees.size(), threads, [&](std::size_t i) { return subtrees[i].refs.size(); }, [&](std::size_t i) {
    build_kd_subtree(std::move(subtrees[i]), config, max_depth, built[i]);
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
      out.nodes.push_back({KdBuildNode::kLeaf, static_cast<std::uint32_t>(out.ids.size()), static_cast<std::uint32_t>(node.ids.size()), 0.0f});
      out.ids.insert(out.ids.end(), node.ids.begin(), node.ids.end());
    } else {
      const KdSubtree& sub = built[node.below];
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
