#include "atracer/accel/kdtree/kdtree.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "atracer/accel/common/interval.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/accel/common/tree_check.h"
#include "atracer/accel/common/binning.h"
#include "atracer/util/error.h"

namespace atracer {
namespace {

struct Ref {
  std::uint32_t id;
  BBox bounds;  ///< The triangle's box clipped to the node's box.
};

BBox intersect_boxes(const BBox& a, const BBox& b) { return {max(a.lo, b.lo), min(a.hi, b.hi)}; }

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
  std::vector<Ref> root(n);
  for (std::size_t i = 0; i < n; ++i) {
    root[i] = {static_cast<std::uint32_t>(i), conservative_bounds(scene.triangle(i))};
    box_.extend(root[i].bounds);
  }
  const unsigned max_depth =
      std::min(kMaxDepth, static_cast<unsigned>(8.0 + 1.3 * std::log2(static_cast<double>(n))));
  const unsigned nb = config.bins;
  std::vector<std::uint32_t> starts(nb), ends(nb);
  std::vector<std::uint32_t> leaf_ids;

  struct Task { BBox box; std::vector<Ref> refs; unsigned depth; std::int64_t patch; };
  std::vector<Task> stack;
  stack.push_back({box_, std::move(root), 1, -1});
  while (!stack.empty()) {
    Task t = std::move(stack.back());
    stack.pop_back();
    const auto index = static_cast<std::uint32_t>(nodes_.size());
    nodes_.emplace_back();
    if (t.patch >= 0) nodes_[static_cast<std::size_t>(t.patch)].word |= index << 2;
    depth_ = std::max(depth_, t.depth);
    const auto count = static_cast<std::uint32_t>(t.refs.size());

    // Best plane over all axes: bins over the node's box; a reference
    // starting in bin b counts left of planes above b, ending in bin b right of planes below b+1.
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
    if (best_axis < 0 || best_cost >= config.cost_intersect * static_cast<float>(count)) {
      leaf_ids.clear();
      for (const Ref& r : t.refs) leaf_ids.push_back(r.id);
      BBox unused;
      const std::uint32_t first = tris_.add_leaf(scene, leaf_ids.data(), count, unused);
      nodes_[index].word = (first << 2) | KdNode::kLeaf;
      nodes_[index].value = std::bit_cast<float>(PackedTriangles<kPackWidth>::packs_for(count));
      ++leaves_;
      references_ += count;
      continue;
    }
    const int a = best_axis;
    Task below{t.box, {}, t.depth + 1, -1}, above{t.box, {}, t.depth + 1, static_cast<std::int64_t>(index)};
    below.box.hi[a] = best_plane;
    above.box.lo[a] = best_plane;
    for (const Ref& r : t.refs) {
      const bool planar_on = r.bounds.lo[a] == best_plane && r.bounds.hi[a] == best_plane;
      if (r.bounds.lo[a] < best_plane || planar_on) below.refs.push_back({r.id, intersect_boxes(r.bounds, below.box)});
      if (r.bounds.hi[a] > best_plane) above.refs.push_back({r.id, intersect_boxes(r.bounds, above.box)});
    }
    nodes_[index].word = static_cast<std::uint32_t>(a);
    nodes_[index].value = best_plane;
    t.refs.clear();
    t.refs.shrink_to_fit();
    stack.push_back(std::move(above));
    stack.push_back(std::move(below));  // processed next: it becomes node index + 1
  }
  ATRACER_CHECK(nodes_.size() < (1u << 30), "kd-tree too large for its node encoding");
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
  ATRACER_COUNT(stats, rays, 1);
  if (nodes_.empty()) return false;
  const RayPrecomp rp = box_ray<Watertight>(ray, box_);
  const LanesFor<kPackWidth, Watertight> lanes(ray);
  float t_cull = ray.tmax * kCullPad;
  float tn = ray.tmin, tf = t_cull;
  if (!clip_to_box(box_, rp, tn, tf)) return false;
  struct Entry { std::uint32_t node; float tn, tf; };
  Entry stack[kMaxDepth + 8];
  unsigned sp = 0;
  std::uint32_t current = 0;
  bool found = false;
  for (;;) {
    ATRACER_COUNT(stats, nodes_visited, 1);
    const KdNode& node = nodes_[current];
    if (!node.is_leaf()) {
      const int a = static_cast<int>(node.axis());
      const float s = node.value;
      const std::uint32_t below = current + 1, above = node.index();
      std::uint32_t near_child, far_child;
      float near_tf, far_tn;
      if constexpr (!Watertight) {
        // One split distance; the side of the origin is the near child. (The
        // two-plane step below, used here too, cost the default mode 14%.)
        const float o = rp.org[a];
        if (o == s) {  // on the plane: either side may hold the next hit
          stack[sp++] = {above, tn, tf};
          current = below;
          continue;
        }
        near_child = o < s ? below : above;
        far_child = o < s ? above : below;
        const float ts = (s - o) * rp.inv_dir[a];
        if (!(ts > 0)) { current = near_child; continue; }  // moving away (or parallel): near side only
        near_tf = std::min(pad_up(ts), tf);
        far_tn = std::max(pad_down(ts), tn);
      } else {
        // The plane is the near child's exit and the far child's entry (near:
        // below when moving up the axis), measured from org_far and org_near:
        // pad further on for each side. A ray behind the plane gets a negative
        // exit (near child skipped); a NaN distance (origin in the plane, ray
        // parallel to it) keeps both bounds: both are visited.
        const bool up = rp.sign[a] == 0;
        near_child = up ? below : above;
        far_child = up ? above : below;
        const float t_exit = (s - rp.org_far[a]) * rp.inv_dir[a], t_enter = (s - rp.org_near[a]) * rp.inv_dir[a];
        near_tf = min_bound(pad_up(t_exit), tf);
        far_tn = max_bound(pad_down(t_enter), tn);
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

MemoryStats KdTree::memory() const { return {nodes_.size() * sizeof(KdNode), tris_.ref_bytes(), tris_.triangle_bytes()}; }

std::string KdTree::describe() const {
  char buf[256];
  std::snprintf(buf, sizeof buf, "kdtree (SAH kd-tree): %zu-byte nodes, %zu nodes (%zu leaves), depth %u, %zu references, %zu packs of %d",
                sizeof(KdNode), nodes_.size(), leaves_, depth_, references_, tris_.pack_count(), kPackWidth);
  return buf;
}

}  // namespace atracer
