#include "atracer/accel/bih/bih_builder.h"

#include <algorithm>
#include <bit>
#include <utility>

#include "atracer/accel/common/parallel_build.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/util/parallel.h"

namespace atracer {

namespace {

struct BihTask { std::uint32_t node, begin, end, depth; BBox split_box; };

/// What a build reads: each triangle's conservative box and the box's
/// centre (not the triangle's centroid), and the ids it partitions.
struct BihInput {
  const PrimRef* refs;
  std::uint32_t* ids;
  const Vec3& centre(std::uint32_t id) const { return refs[id].centroid; }
  const BBox& bounds(std::uint32_t id) const { return refs[id].bounds; }
};

/// A node's split: its axis and planes, and its children's tasks (numbered by place_bih).
struct BihSplit {
  int axis = 0;
  float clip[2] = {0, 0};
  BihTask left{}, right{};
};

/// Splits task t (more than max_leaf references). Global heuristic: halve the
/// split box on its longest axis; when one side would be empty, go on in the
/// occupied half without making a node. Big (phase 1 of parallel_build.h):
/// every pass in chunks on `threads` threads with a stable partition through
/// `tmp` (room for t's references); else std::partition on this thread.
template <bool Big>
BihSplit split_bih(const BihInput& in, BihTask t, unsigned threads, std::uint32_t* tmp) {
  std::uint32_t* const ids = in.ids;
  const std::uint32_t count = t.end - t.begin;
  int axis = 0;
  std::uint32_t mid = t.begin;
  bool split = false;
  for (int attempt = 0; attempt < 64 && t.depth < kBihMaxDepth; ++attempt) {
    axis = max_axis(t.split_box.extent());
    const float plane = 0.5f * (t.split_box.lo[axis] + t.split_box.hi[axis]);
    if (!(plane > t.split_box.lo[axis] && plane < t.split_box.hi[axis])) break;  // box no longer splittable
    auto left = [&](std::uint32_t id) { return in.centre(id)[axis] < plane; };
    if constexpr (Big) {
      mid = stable_partition_chunks<2>(ids, t.begin, t.end, tmp, threads,
                                       [&](std::uint32_t id) { return left(id) ? 0u : 1u; })[1];
    } else {
      mid = static_cast<std::uint32_t>(std::partition(ids + t.begin, ids + t.end, left) - ids);
    }
    if (mid == t.begin) { t.split_box.lo[axis] = plane; continue; }
    if (mid == t.end) { t.split_box.hi[axis] = plane; continue; }
    split = true;
    break;
  }
  BBox left_box = t.split_box, right_box = t.split_box;
  if (split) {
    const float plane = 0.5f * (t.split_box.lo[axis] + t.split_box.hi[axis]);
    left_box.hi[axis] = plane;
    right_box.lo[axis] = plane;
  } else {
    // Coincident centres or too deep: object median on the widest axis of the triangles.
    BBox cb;
    for (std::uint32_t i = t.begin; i < t.end; ++i) cb.extend(in.centre(ids[i]));
    axis = max_axis(cb.extent());
    mid = t.begin + count / 2;
    std::nth_element(ids + t.begin, ids + mid, ids + t.end,
                     [&](std::uint32_t x, std::uint32_t y) { return in.centre(x)[axis] < in.centre(y)[axis]; });
  }
  auto planes = [&](std::uint32_t b, std::uint32_t e) {
    std::pair<float, float> p{-kInfinity, kInfinity};  // the left side's max, the right side's min
    for (std::uint32_t i = b; i < e; ++i) {
      if (i < mid) p.first = std::max(p.first, in.bounds(ids[i]).hi[axis]);
      else p.second = std::min(p.second, in.bounds(ids[i]).lo[axis]);
    }
    return p;
  };
  std::pair<float, float> clip;
  if constexpr (Big) {
    clip = reduce_build_chunks(t.begin, t.end, threads, std::pair<float, float>{-kInfinity, kInfinity}, planes,
                               [](std::pair<float, float>& a, const std::pair<float, float>& b) {
                                 a.first = std::max(a.first, b.first);
                                 a.second = std::min(a.second, b.second);
                               });
  } else {
    clip = planes(t.begin, t.end);
  }
  return {axis, {clip.first, clip.second}, {0, t.begin, mid, t.depth + 1, left_box}, {0, mid, t.end, t.depth + 1, right_box}};
}

/// Writes t's node and numbers its children: the next two nodes of `nodes`.
void place_bih(std::vector<BihBuildNode>& nodes, const BihTask& t, BihSplit& split) {
  const auto left = static_cast<std::uint32_t>(nodes.size());
  nodes.emplace_back();
  nodes.emplace_back();
  BihBuildNode& node = nodes[t.node];
  node.axis = static_cast<std::uint32_t>(split.axis);
  node.index = left;
  node.clip[0] = split.clip[0];
  node.clip[1] = split.clip[1];
  split.left.node = left;
  split.right.node = left + 1;
}

void mark_leaf(BihBuildNode& node, const BihTask& t) {
  node.axis = BihBuildNode::kLeaf;
  node.index = t.begin;
  node.count = t.end - t.begin;
}

}  // namespace

void build_bih(const PrimRef* refs, std::uint32_t* ids, std::uint32_t n, const BBox& box, std::uint32_t max_leaf, unsigned threads,
               ScratchBytes& tmp_scratch, BihTree& out) {
  const BihInput in{refs, ids};
  const std::uint32_t big = std::max(kSubtreeRefs, max_leaf);

  // Phase 1 (parallel_build.h): the big nodes, a level at a time.
  std::vector<BihBuildNode>& nodes = out.nodes;
  nodes.clear();
  nodes.reserve(2 * static_cast<std::size_t>(n) / std::max(1u, max_leaf) + 2);
  out.depth = 0;
  std::vector<BihTask> subtrees;
  std::uint32_t* const tmp = n > big ? BuildScratch::room<std::uint32_t>(tmp_scratch, n) : nullptr;
  nodes.emplace_back();
  split_big_tasks(
      BihTask{0, 0, n, 1, box}, [&](const BihTask& t) { return t.end - t.begin > big; },
      [](const BihTask& t) { return t.end - t.begin; }, threads, subtrees,
      [&](const BihTask& t, unsigned th) { return split_bih<true>(in, t, th, tmp + t.begin); },
      [&](const BihTask& t, BihSplit split, std::vector<BihTask>& next) {
        out.depth = std::max(out.depth, t.depth);
        place_bih(nodes, t, split);
        next.push_back(split.left);
        next.push_back(split.right);
      });

  // Phase 2: each subtree on one thread into nodes of its own (local node 0
  // its root), appended in list order.
  std::vector<BuiltSubtree<BihBuildNode>> built(subtrees.size());
  build_subtrees(subtrees.size(), threads, [&](std::size_t i) { return subtrees[i].end - subtrees[i].begin; }, [&](std::size_t i) {
    BuiltSubtree<BihBuildNode>& b = built[i];
    std::vector<BihTask> local;
    local.reserve(2 * kBihMaxDepth + 80);
    b.nodes.assign(1, BihBuildNode{});
    BihTask root = subtrees[i];
    root.node = 0;
    local.push_back(root);
    while (!local.empty()) {
      const BihTask t = local.back();
      local.pop_back();
      b.depth = std::max(b.depth, t.depth);
      if (t.end - t.begin <= max_leaf) {
        mark_leaf(b.nodes[t.node], t);
        continue;
      }
      BihSplit split = split_bih<false>(in, t, 1, nullptr);
      place_bih(b.nodes, t, split);
      local.push_back(split.right);
      local.push_back(split.left);
    }
  });
  for (std::size_t i = 0; i < subtrees.size(); ++i) {
    append_subtree(nodes, subtrees[i].node, built[i].nodes, [](BihBuildNode node, std::uint32_t base) {
      if (!node.is_leaf()) node.index += base;
      return node;
    });
    out.depth = std::max(out.depth, built[i].depth);
  }
}

}  // namespace atracer
