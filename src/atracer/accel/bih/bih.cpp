#include "atracer/accel/bih/bih.h"

#include <algorithm>
#include <cstdio>
#include <numeric>

#include "atracer/accel/common/interval.h"
#include "atracer/accel/common/parallel_build.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/accel/common/tree_check.h"
#include "atracer/util/error.h"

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
  for (int attempt = 0; attempt < 64 && t.depth < Bih::kMaxDepth; ++attempt) {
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
template <class Nodes>
void place_bih(Nodes& nodes, const BihTask& t, BihSplit& split) {
  const auto left = static_cast<std::uint32_t>(nodes.size());
  nodes.emplace_back();
  nodes.emplace_back();
  BihNode& node = nodes[t.node];
  node.word = (left << 2) | static_cast<std::uint32_t>(split.axis);
  node.clip[0] = split.clip[0];
  node.clip[1] = split.clip[1];
  split.left.node = left;
  split.right.node = left + 1;
}

/// A leaf as the build leaves it, before its packs exist: word = (the first
/// of its references in ids << 2) | kLeaf, clip[1] = their count's bits.
void mark_leaf(BihNode& node, const BihTask& t) {
  node.word = (t.begin << 2) | BihNode::kLeaf;
  node.clip[1] = std::bit_cast<float>(t.end - t.begin);
}

}  // namespace

void Bih::build(const SceneView& scene, const BuildConfig& config) {
  take_config(config);
  config.validate();
  const std::size_t n = scene.triangle_count();
  ATRACER_CHECK(n < (1u << 29), "too many triangles for the BIH node encoding");
  const unsigned threads = threads_;
  // The inputs in memory kept from the last build (BuildScratch).
  std::vector<PrimRef>& refs = scratch_.prims;
  refs.resize(n);
  std::uint32_t* const ids = BuildScratch::room<std::uint32_t>(scratch_.refs, n);
  box_ = reduce_build_chunks(
      0, static_cast<std::uint32_t>(n), threads, BBox{},
      [&](std::uint32_t b, std::uint32_t e) {
        BBox box;
        for (std::uint32_t i = b; i < e; ++i) {
          const BBox bounds = conservative_bounds(scene.triangle(i));
          refs[i] = {bounds, bounds.center()};
          ids[i] = i;
          box.extend(bounds);
        }
        return box;
      },
      [](BBox& acc, const BBox& b) { acc.extend(b); });
  const BihInput in{refs.data(), ids};
  nodes_.clear();
  tris_.clear(config.watertight);
  leaves_ = 0;
  depth_ = 0;
  if (n == 0) return;
  const std::uint32_t big = std::max(kSubtreeRefs, config.max_leaf);

  // Phase 1 (parallel_build.h): the big nodes, a level at a time.
  AlignedVector<BihNode>& nodes = nodes_;
  nodes.reserve(2 * n);
  std::vector<BihTask> subtrees;
  std::uint32_t* const tmp = n > big ? BuildScratch::room<std::uint32_t>(scratch_.tmp, n) : nullptr;
  nodes.emplace_back();
  split_big_tasks(
      BihTask{0, 0, static_cast<std::uint32_t>(n), 1, box_}, [&](const BihTask& t) { return t.end - t.begin > big; }, threads, subtrees,
      [&](const BihTask& t, unsigned th) { return split_bih<true>(in, t, th, tmp + t.begin); },
      [&](const BihTask& t, BihSplit split, std::vector<BihTask>& next) {
        depth_ = std::max(depth_, t.depth);
        place_bih(nodes, t, split);
        next.push_back(split.left);
        next.push_back(split.right);
      });

  // Phase 2: each subtree on one thread into nodes of its own (local node 0
  // its root), appended in list order.
  std::vector<BuiltSubtree<BihNode>> built(subtrees.size());  // leaves are counted below
  parallel_for(subtrees.size(), threads, [&](std::size_t i, unsigned) {
    BuiltSubtree<BihNode>& b = built[i];
    std::vector<BihTask> local;
    local.reserve(2 * kStackSize);
    b.nodes.assign(1, BihNode{});
    BihTask root = subtrees[i];
    root.node = 0;
    local.push_back(root);
    while (!local.empty()) {
      const BihTask t = local.back();
      local.pop_back();
      b.depth = std::max(b.depth, t.depth);
      if (t.end - t.begin <= config.max_leaf) {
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
    append_subtree(nodes, subtrees[i].node, built[i].nodes, [](BihNode node, std::uint32_t base) {
      if (!node.is_leaf()) node.word += base << 2;
      return node;
    });
    depth_ = std::max(depth_, built[i].depth);
  }
  ATRACER_CHECK(depth_ <= kStackSize, "BIH deeper than its traversal stack");

  // The leaves' packs, in node order, filled in parallel.
  tris_.reserve(n, n / std::max(1u, config.max_leaf) + 1);
  for (BihNode& node : nodes_) {
    if (!node.is_leaf()) continue;
    const auto count = std::bit_cast<std::uint32_t>(node.clip[1]);
    const std::uint32_t first = tris_.add_leaf_later(ids + node.index(), count);
    node.word = (first << 2) | BihNode::kLeaf;
    node.clip[0] = std::bit_cast<float>(PackedTriangles<kPackWidth>::packs_for(count));
    node.clip[1] = 0;
    ++leaves_;
  }
  tris_.fill_later(scene, threads);
  sweep();  // the SAH cost (the planes it writes are those the build wrote)
}

void Bih::sweep() {
  // Each inner node takes its planes from its children's new bounds.
  SahSum sah{cost_traversal_, cost_intersect_};
  auto leaf_box = [&](const BihNode& node) {
    const BBox box = tris_.leaf_bounds(node.index(), node.packs());
    sah.leaf(box, node.packs() * kPackWidth);
    return box;
  };
  if (nodes_[0].is_leaf()) {
    box_ = leaf_box(nodes_[0]);
  } else {
    box_ = sweep_post_order<2, kStackSize>(
        0, sah,
        [&](std::uint32_t k, int c, BBox& box) {
          const std::uint32_t child = nodes_[k].index() + static_cast<std::uint32_t>(c);
          if (!nodes_[child].is_leaf()) return child;
          box = leaf_box(nodes_[child]);
          return kLeafChild;
        },
        [&](std::uint32_t k, int c, const BBox& box) {
          BihNode& node = nodes_[k];
          const auto a = static_cast<int>(node.axis());
          if (c == 0) node.clip[0] = box.hi[a];
          else node.clip[1] = box.lo[a];
        });
  }
  sah_cost_ = sah.cost(box_);
}

void Bih::save(BlobWriter& out) const {
  out.array(nodes_);
  tris_.save(out);
  out.pod(box_);
  out.pod<std::uint64_t>(leaves_);
}

void Bih::load(BlobReader& in, const BuildConfig& config, const SceneView& view) {
  const auto triangles = static_cast<std::uint32_t>(view.triangle_count());
  take_config(config);
  in.array(nodes_, "the BIH nodes");
  tris_.load(in, view, config.watertight);
  box_ = in.pod<BBox>("the scene box");
  leaves_ = in.pod<std::uint64_t>("the leaf count");
  if (triangles && nodes_.empty()) throw in.corrupt("a BIH over triangles has no nodes");
  depth_ = check_tree(in, nodes_.size(), kStackSize, [&](std::uint32_t k, auto&& child) {
    const BihNode& node = nodes_[k];
    if (node.is_leaf()) {
      check_pack_range(in, node.index(), node.packs(), tris_.pack_count());
    } else {
      child(node.index());
      child(std::uint64_t{node.index()} + 1);
    }
  });
}

template <bool AnyHit, bool Watertight>
bool Bih::traverse(Ray& ray, Hit* hit, TraversalStats* stats) const {
  return traverse_intervals<AnyHit, Watertight, kStackSize>(
      nodes_.empty(), box_, tris_, ray, hit, stats,
      [this](const RayPrecomp& rp, IntervalEntry& cur, IntervalEntry* stack, unsigned& sp) {
        const BihNode& node = nodes_[cur.ref];
        if (node.is_leaf()) return IntervalStep::leaf(node.index(), node.packs());
        // Left child spans (-inf, clip0] on the axis, right child [clip1, inf):
        // moving up the axis the left child is near, and clip0 its exit plane.
        const int a = static_cast<int>(node.axis());
        const std::uint32_t left = node.index();
        return rp.sign[a] ? descend_two(rp, a, node.clip[1], node.clip[0], left + 1, left, cur, stack, sp)
                          : descend_two(rp, a, node.clip[0], node.clip[1], left, left + 1, cur, stack, sp);
      });
}
ATRACER_TRAVERSAL_INSTANCES(Bih);

std::string Bih::describe() const {
  char buf[256];
  std::snprintf(buf, sizeof buf, "bih (bounding interval hierarchy): %zu-byte nodes, %zu nodes (%zu leaves), depth %u, %zu packs of %d",
                sizeof(BihNode), nodes_.size(), leaves_, depth_, tris_.pack_count(), kPackWidth);
  return buf;
}

}  // namespace atracer
