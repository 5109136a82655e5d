#include "atracer/accel/sbvh/sbvh.h"

#include <cmath>
#include <cstdio>

#include "atracer/accel/common/box_traversal.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/accel/common/slot_nodes.h"
#include "atracer/util/error.h"

namespace atracer {
namespace {

/// The axis along which two sibling boxes lie apart (the split axis of their parent).
std::uint8_t split_axis(const BBox& a, const BBox& b) {
  const Vec3 d = b.center() - a.center();
  return static_cast<std::uint8_t>(max_axis({std::fabs(d.x), std::fabs(d.y), std::fabs(d.z)}));
}

}  // namespace

void Sbvh::build(const SceneView& scene, const BuildConfig& config) {
  take_config(config);
  BinaryTree& tree = tree_scratch_;
  build_binary(scene, config, scratch_, tree, LeafRule{});
  nodes_.clear();
  box_ = BBox{};
  tris_.clear(config.watertight);
  leaves_ = 0;
  depth_ = 0;
  sah_cost_ = 0;  // an empty scene's (sum_cost() sets it otherwise)
  if (tree.nodes.empty()) return;
  nodes_.reserve(tree.nodes.size() / 2 + 1);
  tris_.reserve(tree.prim_ids.size(), tree.leaves);  // more than the triangles where spatial splits put one in two leaves

  struct Task { std::uint32_t bin, qnode, depth; };
  std::vector<Task> stack;
  stack.reserve(2 * kBinaryStackSize);
  // The root: a binary root leaf becomes a node with one leaf slot.
  nodes_.emplace_back();
  stack.push_back({0, 0, 1});
  while (!stack.empty()) {
    const Task task = stack.back();
    stack.pop_back();
    depth_ = std::max(depth_, task.depth);
    const BvhNode& b = tree.nodes[task.bin];
    std::uint32_t slot_bin[4] = {kInvalidId, kInvalidId, kInvalidId, kInvalidId};
    std::uint8_t axes[3] = {0, 0, 0};
    if (b.is_leaf()) {
      slot_bin[0] = task.bin;
    } else {
      const std::uint32_t pair[2] = {b.first, b.first + 1};
      axes[0] = split_axis(tree.nodes[pair[0]].bounds, tree.nodes[pair[1]].bounds);
      for (int p = 0; p < 2; ++p) {
        const BvhNode& c = tree.nodes[pair[p]];
        if (c.is_leaf()) {
          slot_bin[2 * p] = pair[p];
        } else {
          slot_bin[2 * p] = c.first;
          slot_bin[2 * p + 1] = c.first + 1;
          axes[1 + p] = split_axis(tree.nodes[c.first].bounds, tree.nodes[c.first + 1].bounds);
        }
      }
    }
    QbvhNode q{};
    for (int k = 0; k < 3; ++k) q.axis[k] = axes[k];
    for (int c = 0; c < 4; ++c) {
      if (slot_bin[c] == kInvalidId) {
        q.child[c] = QbvhNode::kEmptySlot;
        set_slot_box(q, c, BBox{});
        continue;
      }
      const BvhNode& s = tree.nodes[slot_bin[c]];
      if (s.is_leaf()) {
        // The packs are filled after the collapse, in parallel (fill_later);
        // the slot's box is the binary leaf's, the same conservative bounds.
        const BBox box = s.bounds;
        const std::uint32_t first = tris_.add_leaf_later(&tree.prim_ids[s.first], s.count);
        ATRACER_CHECK(first < QbvhNode::kLeafBit && PackedTriangles<kPackWidth>::packs_for(s.count) <= 0xffffu,
                      "leaf does not fit the node encoding");
        q.child[c] = QbvhNode::kLeafBit | first;
        q.packs[c] = static_cast<std::uint16_t>(PackedTriangles<kPackWidth>::packs_for(s.count));
        set_slot_box(q, c, box);
        ++leaves_;
      } else {
        const auto index = static_cast<std::uint32_t>(nodes_.size());
        nodes_.emplace_back();
        q.child[c] = index;
        set_slot_box(q, c, s.bounds);
        stack.push_back({slot_bin[c], index, task.depth + 1});
      }
    }
    nodes_[task.qnode] = q;
  }
  // No pack bounds: nothing reads them before a refit computes them.
  tris_.fill_later(scene, threads_, scratch_.copy(), PackBounds::skip);
  built(config);
  sum_cost();  // the SAH cost, from the slot boxes the build wrote (see SlotTree::sum_cost)
}

void Sbvh::load(BlobReader& in, const BuildConfig& config, const SceneView& view) {
  load_slots(in, config, view, "SBVH", "an SBVH", [&](const QbvhNode& q) {
    for (int a = 0; a < 3; ++a)
      if (q.axis[a] > 2) throw in.corrupt("an SBVH node has axis " + std::to_string(q.axis[a]));
  });
}

template <bool AnyHit, bool Watertight>
bool Sbvh::traverse(TraceRay<AnyHit>& ray, Hit* hit, TraversalStats* stats) const {
  ATRACER_COUNT(stats, rays, 1);
  if (nodes_.empty()) return false;
  // The pieces of box_traversal.h: the four-slot slab test, the packs' leaf
  // test, and the traverser, with DHK08's order for closest hit and slot
  // order for any hit.
  const RayPrecomp rp = box_ray<Watertight>(ray, box_);
  const SlabRay<4, false> slab(rp, ray);
  const LanesFor<kPackWidth, Watertight> lanes(ray);
  float t_cull = ray.tmax * kCullPad;
  bool found = false;
  // Any hit's entries carry no distance (SlotStackEntry).
  using Entry = SlotStackEntry<AnyHit>;
  // Each level pops one entry and pushes up to four: 3d + 1 entries at depth d,
  // and a loaded tree may be kBinaryStackSize deep (check_tree).
  return traverse_boxes<AnyHit, 3 * kBinaryStackSize + 1>(
      slot_entry<AnyHit>(0, 0, ray.tmin), t_cull, found,
      [](const Entry& e) ATRACER_INLINE_LAMBDA { return (e.ref & QbvhNode::kLeafBit) != 0; },
      [&](const Entry& e) ATRACER_INLINE_LAMBDA {
        return test_leaf<AnyHit>(tris_, e.ref & ~QbvhNode::kLeafBit, e.packs, lanes, ray, hit, found, t_cull, stats);
      },
      [&](Entry& e, Entry* stk, unsigned& sp) ATRACER_INLINE_LAMBDA {
        const QbvhNode& q = nodes_[e.ref];
        simd::vfloat<4> tn;
        const unsigned hits = slab.test(q, t_cull, tn);
        if (!hits) return false;
        auto make = [&](int c) ATRACER_INLINE_LAMBDA { return slot_entry<AnyHit>(q.child[c], q.packs[c], tn[c]); };
        if constexpr (AnyHit) {
          e = slot_order(hits, make, stk, sp);
        } else {
          // DHK08 order: the pair the ray meets first on axis[0], then each pair by its own axis.
          const int first_pair = rp.sign[q.axis[0]] ? 2 : 0;
          const int order[4] = {first_pair + rp.sign[q.axis[1 + first_pair / 2]],
                                first_pair + 1 - rp.sign[q.axis[1 + first_pair / 2]],
                                (2 - first_pair) + rp.sign[q.axis[1 + (2 - first_pair) / 2]],
                                (2 - first_pair) + 1 - rp.sign[q.axis[1 + (2 - first_pair) / 2]]};
          unsigned left = hits;  // the hit children not yet entered; the last one is the nearest in order
          for (int k = 3; k >= 0; --k) {
            const int c = order[k];
            if (!(hits & (1u << c))) continue;
            left &= ~(1u << c);
            if (left) stk[sp++] = make(c);
            else e = make(c);
          }
        }
        return true;
      },
      stats);
}
ATRACER_TRAVERSAL_INSTANCES(Sbvh);

std::string Sbvh::describe() const {
  char buf[256];
  std::snprintf(buf, sizeof buf,
                "sbvh (shallow 4-wide BVH, DHK08): %zu-byte nodes, %zu nodes, %zu leaves in child slots, depth %u, "
                "%zu triangle packs of %d",
                sizeof(QbvhNode), nodes_.size(), leaves_, depth_, tris_.pack_count(), kPackWidth);
  return buf;
}

}  // namespace atracer
