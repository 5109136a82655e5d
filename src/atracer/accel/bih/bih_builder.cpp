#include "atracer/accel/bih/bih_builder.h"

#include <algorithm>
#include <bit>
#include <utility>

#include "atracer/accel/common/build_tasks.h"
#include "atracer/accel/common/parallel_build.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/util/aligned.h"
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

/// A node's split: its axis and planes, and its children's tasks.
struct BihSplit {
  int axis = 0;
  float clip[2] = {0, 0};
  BihTask left{}, right{};
};

/// Splits task t (more than max_leaf references). Global heuristic: halve the
/// split box on its longest axis; when one side would be empty, go on in the
/// occupied half without making a node. Big (a task of build_tasks.h):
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

/// Writes a split node (nodes[node]) whose children are nodes first and first + 1.
void write_bih(std::vector<BihBuildNode>& nodes, std::uint32_t node, const BihSplit& split, std::uint32_t first) {
  BihBuildNode& n = nodes[node];
  n.axis = static_cast<std::uint32_t>(split.axis);
  n.index = first;
  n.clip[0] = split.clip[0];
  n.clip[1] = split.clip[1];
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

  // The nodes as tasks (build_tasks.h): a node of more than `big` references
  // is split, its children becoming tasks; a smaller one is a subtree built
  // by one thread into nodes of its own (local node 0 its root), appended in
  // the layout's order.
  std::vector<BihBuildNode>& nodes = out.nodes;
  nodes.clear();
  reserve_huge(nodes, 2 * static_cast<std::size_t>(n) / std::max(1u, max_leaf) + 2);
  out.depth = 0;
  std::uint32_t* const tmp = n > big ? BuildScratch::room<std::uint32_t>(tmp_scratch, n) : nullptr;
  using Tasks = BuildTasks<BihTask, BihSplit, BuiltSubtree<BihBuildNode>>;
  auto refs_of = [](const BihTask& t) { return std::size_t{t.end - t.begin}; };
  Tasks tasks(BihTask{0, 0, n, 1, box});
  tasks.run(
      threads, refs_of, [&](const BihTask& t) { return t.end - t.begin > big; }, refs_of,
      [&](const BihTask& t, unsigned th, std::vector<BihTask>& kids) {
        BihSplit split = split_bih<true>(in, t, th, tmp + t.begin);
        kids.push_back(split.left);
        kids.push_back(split.right);
        return split;
      },
      [&](const BihTask& root, BuiltSubtree<BihBuildNode>& b) {
        std::vector<BihTask> local;
        local.reserve(2 * kBihMaxDepth + 80);
        b.nodes.assign(1, BihBuildNode{});
        local.push_back(root);
        local.back().node = 0;
        while (!local.empty()) {
          const BihTask t = local.back();
          local.pop_back();
          b.depth = std::max(b.depth, t.depth);
          if (t.end - t.begin <= max_leaf) {
            mark_leaf(b.nodes[t.node], t);
            continue;
          }
          BihSplit split = split_bih<false>(in, t, 1, nullptr);
          const auto left = static_cast<std::uint32_t>(b.nodes.size());
          b.nodes.resize(left + 2);
          write_bih(b.nodes, t.node, split, left);
          split.left.node = left;
          split.right.node = left + 1;
          local.push_back(split.right);
          local.push_back(split.left);
        }
      });
  nodes.emplace_back();
  tasks.lay_out(
      [&](const Tasks::Record& rec, std::uint32_t first) {
        out.depth = std::max(out.depth, rec.task.depth);
        nodes.resize(first + 2);
        write_bih(nodes, rec.node, *rec.split, first);
      },
      [&](const Tasks::Record& rec) {
        append_subtree(nodes, rec.node, rec.built.nodes, [](BihBuildNode node, std::uint32_t base) {
          if (!node.is_leaf()) node.index += base;
          return node;
        });
        out.depth = std::max(out.depth, rec.built.depth);
      });
}

}  // namespace atracer
