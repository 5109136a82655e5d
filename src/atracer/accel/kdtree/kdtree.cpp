#include "atracer/accel/kdtree/kdtree.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "atracer/accel/common/interval.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/accel/common/tree_check.h"
#include "atracer/accel/common/binning.h"
#include "atracer/accel/common/parallel_build.h"
#include "atracer/util/error.h"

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
/// node, above = `index()`, both local), a leaf's word holding its ordinal in
/// `leaves` (a range of `ids`) until the packs are made.
struct KdSubtree {
  std::vector<KdNode> nodes;
  std::vector<std::uint32_t> ids;
  std::vector<std::pair<std::uint32_t, std::uint32_t>> leaves;  ///< first id, count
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
    if (e.patch >= 0) out.nodes[static_cast<std::size_t>(e.patch)].word |= index << 2;
    out.depth = std::max(out.depth, e.task.depth);
    KdSplit split = split_kd(e.task, config, max_depth, starts, ends);
    if (split.leaf) {
      out.nodes[index].word = (static_cast<std::uint32_t>(out.leaves.size()) << 2) | KdNode::kLeaf;
      out.leaves.emplace_back(static_cast<std::uint32_t>(out.ids.size()), static_cast<std::uint32_t>(e.task.refs.size()));
      for (const Ref& r : e.task.refs) out.ids.push_back(r.id);
      continue;
    }
    out.nodes[index].word = static_cast<std::uint32_t>(split.axis);
    out.nodes[index].value = split.plane;
    e.task.refs = {};  // its memory, before the children's grows
    stack.push_back({std::move(split.above), static_cast<std::int64_t>(index)});
    stack.push_back({std::move(split.below), -1});  // processed next: it becomes node index + 1
  }
}

}  // namespace

void KdTree::build(const SceneView& scene, const BuildConfig& config) {
  take_config(config);
  config.validate();
  config_ = config;
  const std::size_t n = scene.triangle_count();
  nodes_.clear();
  tris_.clear(config.watertight);
  leaves_ = references_ = 0;
  depth_ = 0;
  box_ = BBox{};
  if (n == 0) return;
  const unsigned threads = threads_;
  KdTask root{{}, std::vector<Ref>(n), 1, 0};
  box_ = reduce_build_chunks(
      0, static_cast<std::uint32_t>(n), threads, BBox{},
      [&](std::uint32_t b, std::uint32_t e) {
        BBox box;
        for (std::uint32_t i = b; i < e; ++i) {
          root.refs[i] = {i, conservative_bounds(scene.triangle(i))};
          box.extend(root.refs[i].bounds);
        }
        return box;
      },
      [](BBox& acc, const BBox& b) { acc.extend(b); });
  root.box = box_;
  const unsigned max_depth =
      std::min(kMaxDepth, static_cast<unsigned>(8.0 + 1.3 * std::log2(static_cast<double>(n))));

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
      std::move(root), [&](const KdTask& t) { return t.refs.size() > big; }, threads, subtrees,
      [&](const KdTask& t, unsigned) {
        std::vector<std::uint32_t> starts(config.bins), ends(config.bins);
        return split_kd(t, config, max_depth, starts, ends);
      },
      [&](const KdTask& t, KdSplit split, std::vector<KdTask>& next) {
        depth_ = std::max(depth_, t.depth);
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
  parallel_for(subtrees.size(), threads, [&](std::size_t i, unsigned) {
    build_kd_subtree(std::move(subtrees[i]), config, max_depth, built[i]);
  });

  // The nodes in depth-first order (below = the next node), each leaf's word
  // holding its ordinal in `leaf_ids` until its packs are made.
  std::vector<std::pair<const std::uint32_t*, std::uint32_t>> leaf_ids;
  struct Emit { std::uint32_t top; std::int64_t patch; };
  std::vector<Emit> stack{{0, -1}};
  while (!stack.empty()) {
    const Emit e = stack.back();
    stack.pop_back();
    const auto index = static_cast<std::uint32_t>(nodes_.size());
    if (e.patch >= 0) nodes_[static_cast<std::size_t>(e.patch)].word |= index << 2;
    const Top& node = top[e.top];
    if (node.kind == Top::kInner) {
      nodes_.push_back({static_cast<std::uint32_t>(node.axis), node.plane});
      stack.push_back({node.above, static_cast<std::int64_t>(index)});
      stack.push_back({node.below, -1});
    } else if (node.kind == Top::kLeaf) {
      nodes_.push_back({(static_cast<std::uint32_t>(leaf_ids.size()) << 2) | KdNode::kLeaf, 0.0f});
      leaf_ids.emplace_back(node.ids.data(), static_cast<std::uint32_t>(node.ids.size()));
    } else {
      const KdSubtree& sub = built[node.below];
      const auto base = static_cast<std::uint32_t>(leaf_ids.size());
      for (KdNode k : sub.nodes) {
        k.word += (k.is_leaf() ? base : index) << 2;
        nodes_.push_back(k);
      }
      for (const auto& [first, count] : sub.leaves) leaf_ids.emplace_back(sub.ids.data() + first, count);
      depth_ = std::max(depth_, sub.depth);
    }
  }
  ATRACER_CHECK(nodes_.size() < (1u << 30), "kd-tree too large for its node encoding");
  std::size_t references = 0;
  for (const auto& leaf : leaf_ids) references += leaf.second;
  tris_.reserve(references, leaf_ids.size());
  for (KdNode& k : nodes_) {
    if (!k.is_leaf()) continue;
    const auto [ids, count] = leaf_ids[k.index()];
    const std::uint32_t first = tris_.add_leaf_later(ids, count);
    k.word = (first << 2) | KdNode::kLeaf;
    k.value = std::bit_cast<float>(PackedTriangles<kPackWidth>::packs_for(count));
    ++leaves_;
    references_ += count;
  }
  tris_.fill_later(scene, threads);
}

void KdTree::save(BlobWriter& out) const {
  out.array(nodes_);
  tris_.save(out);
  out.pod(box_);
  out.pod<std::uint64_t>(leaves_);
  out.pod<std::uint64_t>(references_);
}

void KdTree::load(BlobReader& in, const BuildConfig& config, const SceneView& view) {
  const auto triangles = static_cast<std::uint32_t>(view.triangle_count());
  take_config(config);
  config_ = config;
  in.array(nodes_, "the kd-tree nodes");
  tris_.load(in, view, config.watertight);
  box_ = in.pod<BBox>("the scene box");
  leaves_ = in.pod<std::uint64_t>("the leaf count");
  references_ = in.pod<std::uint64_t>("the reference count");
  if (triangles && nodes_.empty()) throw in.corrupt("a kd-tree over triangles has no nodes");
  depth_ = check_tree(in, nodes_.size(), kMaxDepth, [&](std::uint32_t k, auto&& child) {
    const KdNode& node = nodes_[k];
    if (node.is_leaf()) {
      check_pack_range(in, node.index(), node.packs(), tris_.pack_count());
    } else {
      child(std::uint64_t{k} + 1);  // below: the next node
      child(node.index());          // above
    }
  });
}

template <bool AnyHit, bool Watertight>
bool KdTree::traverse(Ray& ray, Hit* hit, TraversalStats* stats) const {
  return traverse_intervals<AnyHit, Watertight, kMaxDepth + 8>(
      nodes_.empty(), box_, tris_, ray, hit, stats,
      [this](const RayPrecomp& rp, IntervalEntry& cur, IntervalEntry* stack, unsigned& sp) {
        const KdNode& node = nodes_[cur.ref];
        if (node.is_leaf()) return IntervalStep::leaf(node.index(), node.packs());
        const int a = static_cast<int>(node.axis());
        const float s = node.value;
        const std::uint32_t below = cur.ref + 1, above = node.index();
        if constexpr (!Watertight) {
          // One split distance; the side of the origin is the near child. (The
          // two-plane step below, used here too, cost the default mode 14%.)
          const float o = rp.org[a];
          if (o == s) {  // on the plane: either side may hold the next hit
            stack[sp++] = {above, 0, cur.tn, cur.tf};
            cur.ref = below;
            return IntervalStep::descend();
          }
          const std::uint32_t near_child = o < s ? below : above, far_child = o < s ? above : below;
          const float ts = (s - o) * rp.inv_dir[a];
          cur.ref = near_child;
          if (!(ts > 0)) return IntervalStep::descend();  // moving away (or parallel): near side only
          return descend_split(near_child, far_child, std::min(pad_up(ts), cur.tf), std::max(pad_down(ts), cur.tn), cur, stack, sp);
        } else {
          // The plane is the near child's exit and the far child's entry (near:
          // below when moving up the axis). A ray behind the plane gets a
          // negative exit: the near child is skipped.
          return rp.sign[a] ? descend_two(rp, a, s, s, above, below, cur, stack, sp) : descend_two(rp, a, s, s, below, above, cur, stack, sp);
        }
      });
}
ATRACER_TRAVERSAL_INSTANCES(KdTree);

std::string KdTree::describe() const {
  char buf[256];
  std::snprintf(buf, sizeof buf, "kdtree (SAH kd-tree): %zu-byte nodes, %zu nodes (%zu leaves), depth %u, %zu references, %zu packs of %d",
                sizeof(KdNode), nodes_.size(), leaves_, depth_, references_, tris_.pack_count(), kPackWidth);
  return buf;
}

}  // namespace atracer
