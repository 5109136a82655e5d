#include "atracer/accel/bih/bih.h"

#include <algorithm>
#include <cstdio>
#include <numeric>

#include "atracer/accel/common/interval.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/accel/common/tree_check.h"
#include "atracer/util/error.h"

namespace atracer {

void Bih::build(const SceneView& scene, const BuildConfig& config) {
  take_config(config);
  config.validate();
  const std::size_t n = scene.triangle_count();
  ATRACER_CHECK(n < (1u << 29), "too many triangles for the BIH node encoding");
  std::vector<BBox> bounds(n);
  std::vector<Vec3> centres(n);
  box_ = BBox{};
  for (std::size_t i = 0; i < n; ++i) {
    bounds[i] = conservative_bounds(scene.triangle(i));
    centres[i] = bounds[i].center();
    box_.extend(bounds[i]);
  }
  std::vector<std::uint32_t> ids(n);
  std::iota(ids.begin(), ids.end(), 0u);
  nodes_.clear();
  tris_.clear(config.watertight);
  leaves_ = 0;
  depth_ = 0;
  if (n == 0) return;
  nodes_.reserve(2 * n);
  tris_.reserve(n, n / std::max(1u, config.max_leaf) + 1);

  struct Task { std::uint32_t node, begin, end, depth; BBox split_box; };
  std::vector<Task> stack;
  stack.reserve(2 * kStackSize);
  nodes_.emplace_back();
  stack.push_back({0, 0, static_cast<std::uint32_t>(n), 1, box_});
  auto make_leaf = [&](const Task& t) {
    BBox leaf_box;
    const std::uint32_t first = tris_.add_leaf(scene, ids.data() + t.begin, t.end - t.begin, leaf_box);
    BihNode& node = nodes_[t.node];
    node.word = (first << 2) | BihNode::kLeaf;
    node.clip[0] = std::bit_cast<float>(PackedTriangles<kPackWidth>::packs_for(t.end - t.begin));
    node.clip[1] = 0;
    ++leaves_;
  };
  while (!stack.empty()) {
    Task t = stack.back();
    stack.pop_back();
    depth_ = std::max(depth_, t.depth);
    const std::uint32_t count = t.end - t.begin;
    if (count <= config.max_leaf) { make_leaf(t); continue; }
    // Global heuristic: halve the split box on its longest axis; when one side
    // would be empty, continue in the occupied half without making a node.
    int axis = 0;
    std::uint32_t mid = t.begin;
    bool split = false;
    for (int attempt = 0; attempt < 64 && t.depth < kMaxDepth; ++attempt) {
      axis = max_axis(t.split_box.extent());
      const float plane = 0.5f * (t.split_box.lo[axis] + t.split_box.hi[axis]);
      if (!(plane > t.split_box.lo[axis] && plane < t.split_box.hi[axis])) break;  // box no longer splittable
      std::uint32_t* m = std::partition(ids.data() + t.begin, ids.data() + t.end,
                                        [&](std::uint32_t id) { return centres[id][axis] < plane; });
      mid = static_cast<std::uint32_t>(m - ids.data());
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
      for (std::uint32_t i = t.begin; i < t.end; ++i) cb.extend(centres[ids[i]]);
      axis = max_axis(cb.extent());
      mid = t.begin + count / 2;
      std::nth_element(ids.data() + t.begin, ids.data() + mid, ids.data() + t.end,
                       [&](std::uint32_t x, std::uint32_t y) { return centres[x][axis] < centres[y][axis]; });
    }
    float left_max = -kInfinity, right_min = kInfinity;
    for (std::uint32_t i = t.begin; i < mid; ++i) left_max = std::max(left_max, bounds[ids[i]].hi[axis]);
    for (std::uint32_t i = mid; i < t.end; ++i) right_min = std::min(right_min, bounds[ids[i]].lo[axis]);
    const auto left = static_cast<std::uint32_t>(nodes_.size());
    nodes_.emplace_back();
    nodes_.emplace_back();
    BihNode& node = nodes_[t.node];
    node.word = (left << 2) | static_cast<std::uint32_t>(axis);
    node.clip[0] = left_max;
    node.clip[1] = right_min;
    stack.push_back({left + 1, mid, t.end, t.depth + 1, right_box});
    stack.push_back({left, t.begin, mid, t.depth + 1, left_box});
  }
  ATRACER_CHECK(depth_ <= kStackSize, "BIH deeper than its traversal stack");
  sweep();  // the SAH cost (the planes it writes are those the build wrote)
}

void Bih::refit(const SceneView& scene) {
  // An empty scene builds no nodes; its refit, like bvh's and brute's, has nothing to do.
  if (nodes_.empty()) {
    ATRACER_CHECK(scene.triangle_count() == 0, "refit needs the topology of the last build (refit before build?)");
    return;
  }
  tris_.refit(scene, threads_);
  sweep();
}

void Bih::sweep() {
  // Post-order with an explicit stack: each inner node takes its planes from
  // its children's new bounds. No allocation: the stack is bounded by depth.
  SahSum sah{cost_traversal_, cost_intersect_};
  struct Frame { std::uint32_t node; int state; BBox left; };
  Frame stack[kStackSize + 1];
  unsigned sp = 0;
  stack[sp++] = {0, 0, BBox{}};
  BBox ret;
  while (sp > 0) {
    Frame& f = stack[sp - 1];
    BihNode& node = nodes_[f.node];
    if (node.is_leaf()) {
      ret = tris_.leaf_bounds(node.index(), node.packs());
      sah.leaf(ret, node.packs() * kPackWidth);
      --sp;
    } else if (f.state == 0) {
      f.state = 1;
      stack[sp++] = {node.index(), 0, BBox{}};
    } else if (f.state == 1) {
      f.left = ret;
      f.state = 2;
      stack[sp++] = {node.index() + 1, 0, BBox{}};
    } else {
      const int a = static_cast<int>(node.axis());
      node.clip[0] = f.left.hi[a];
      node.clip[1] = ret.lo[a];
      ret = merge(f.left, ret);
      sah.inner(ret);
      --sp;
    }
  }
  box_ = ret;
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
  ATRACER_COUNT(stats, rays, 1);
  if (nodes_.empty()) return false;
  const RayPrecomp rp = box_ray<Watertight>(ray, box_);
  const LanesFor<kPackWidth, Watertight> lanes(ray);
  float t_cull = ray.tmax * kCullPad;
  float tn = ray.tmin, tf = t_cull;
  if (!clip_to_box(box_, rp, tn, tf)) return false;

  struct Entry { std::uint32_t node; float tn, tf; };
  Entry stack[kStackSize];
  unsigned sp = 0;
  std::uint32_t current = 0;
  bool found = false;
  for (;;) {
    ATRACER_COUNT(stats, nodes_visited, 1);
    const BihNode& node = nodes_[current];
    if (!node.is_leaf()) {
      const int a = static_cast<int>(node.axis());
      // Left child spans (-inf, clip0] on the axis, right child [clip1, inf).
      // clip[0] is the left child's exit plane when moving up the axis and its
      // entry plane when moving down; clip[1] the other way round.
      const float t_left = (node.clip[0] - (rp.sign[a] ? rp.org_near[a] : rp.org_far[a])) * rp.inv_dir[a];
      const float t_right = (node.clip[1] - (rp.sign[a] ? rp.org_far[a] : rp.org_near[a])) * rp.inv_dir[a];
      const std::uint32_t left = node.index();
      std::uint32_t near_child, far_child;
      float near_tf, far_tn;
      if (!rp.sign[a]) {  // moving up the axis: left is near
        near_child = left; far_child = left + 1;
        near_tf = min_bound(pad_up(t_left), tf);
        far_tn = max_bound(pad_down(t_right), tn);
      } else {
        near_child = left + 1; far_child = left;
        near_tf = min_bound(pad_up(t_right), tf);
        far_tn = max_bound(pad_down(t_left), tn);
      }
      const bool near_ok = tn <= near_tf, far_ok = far_tn <= tf;
      if (near_ok && far_ok) {
        stack[sp++] = {far_child, far_tn, tf};
        current = near_child;
        tf = near_tf;
        continue;
      }
      if (near_ok) { current = near_child; tf = near_tf; continue; }
      if (far_ok) { current = far_child; tn = far_tn; continue; }
    } else {
      if (test_leaf<AnyHit>(tris_, node.index(), node.packs(), lanes, ray, hit, found, t_cull, stats)) return true;
    }
    for (;;) {
      if (sp == 0) return found;
      const Entry e = stack[--sp];
      tn = e.tn;
      tf = std::min(e.tf, t_cull);
      if (tn <= tf) { current = e.node; break; }
    }
  }
}

MemoryStats Bih::memory() const { return {nodes_.size() * sizeof(BihNode), tris_.ref_bytes(), tris_.triangle_bytes()}; }

std::string Bih::describe() const {
  char buf[256];
  std::snprintf(buf, sizeof buf, "bih (bounding interval hierarchy): %zu-byte nodes, %zu nodes (%zu leaves), depth %u, %zu packs of %d",
                sizeof(BihNode), nodes_.size(), leaves_, depth_, tris_.pack_count(), kPackWidth);
  return buf;
}

}  // namespace atracer
