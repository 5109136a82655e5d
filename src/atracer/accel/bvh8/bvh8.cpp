#include "atracer/accel/bvh8/bvh8.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>
#include <cstdio>

#include "atracer/accel/common/box_traversal.h"
#include "atracer/accel/common/slot_nodes.h"
#include "atracer/util/error.h"
#include "atracer/util/aligned.h"

namespace atracer {
namespace {

constexpr int kW = Bvh8Node::kWidth;

}  // namespace

void Bvh8::build(const SceneView& scene, const BuildConfig& config) {
  take_config(config);
  BinaryTree& tree = tree_scratch_;
  BuildConfig c = config;
  c.bins = std::max(c.bins, kMinBins);
  if (c.quality == BuildQuality::high) c.cost_traversal *= kHighTraversalCost;  // the reported SAH keeps the caller's K_T
  build_binary(scene, c, scratch_, tree, LeafRule{kPackWidth}, &scratch_.areas);
  tris_.clear(config.watertight);
  // Embree's slot order (see SlotOrder). Measured on bench --quick's rays,
  // one thread, two alternating rounds against the collapse's order, bvh8's
  // ratio to Embree: AO kitchen 1.00x -> 1.24x, sponza 0.88x -> 0.94x, the
  // dragon 1.17x (unchanged); shadow sponza 1.16x -> 1.20x, kitchen 1.19x
  // (unchanged); kitchen's shadow packets 0.86x -> 0.84x. The reverse order
  // (fewest first in the slots) was worse: AO kitchen 0.77x, shadow 1.08x.
  // Refined since (SlotOrder::most_cover_last): AO on sponza a further 1.11x.
  collapse_wide(tree, wide_scratch_, SlotOrder::most_cover_last, scratch_.areas, threads_);
  encode(tree, wide_scratch_);
  built(config);
  sah_cost_ = 0;  // an empty scene's (sum_cost() sets it otherwise)
  if (nodes_.empty()) return;
  // No pack bounds: nothing reads them before a refit computes them.
  tris_.fill_later(scene, threads_, scratch_.copy(), PackBounds::skip);
  sum_cost();  // the SAH cost, from the slot boxes the build wrote (see SlotTree::sum_cost)
}

void Bvh8::encode(const BinaryTree& tree, const WideTree<kW>& wide) {
  nodes_.clear();
  box_ = BBox{};
  leaves_ = 0;
  depth_ = wide.depth;
  if (wide.nodes.empty()) return;
  reserve_huge(nodes_, wide.nodes.size());
  nodes_.resize(wide.nodes.size());
  tris_.reserve(tree.prim_ids.size(), tree.leaves);
  for (std::size_t k = 0; k < wide.nodes.size(); ++k) {
    const auto& w = wide.nodes[k];
    Bvh8Node q{};
    for (int c = 0; c < kW; ++c) {
      if (c >= w.count) {
        q.child[c] = Bvh8Node::kEmptySlot;
        set_slot_box(q, c, BBox{});
        continue;
      }
      const BvhNode& s = tree.nodes[w.child[c].bin];
      set_slot_box(q, c, s.bounds);
      if (s.is_leaf()) {
        // The packs are filled after the encoding, in parallel (fill_later).
        const std::uint32_t first = tris_.add_leaf_later(&tree.prim_ids[s.first], s.count);
        ATRACER_CHECK(first < Bvh8Node::kLeafBit && PackedTriangles<kPackWidth>::packs_for(s.count) <= 0xffffu,
                      "leaf does not fit the node encoding");
        q.child[c] = Bvh8Node::kLeafBit | first;
        q.packs[c] = static_cast<std::uint16_t>(PackedTriangles<kPackWidth>::packs_for(s.count));
        ++leaves_;
      } else {
        q.child[c] = w.child[c].wide;
      }
    }
    nodes_[k] = q;
  }
}

void Bvh8::load(BlobReader& in, const BuildConfig& config, const SceneView& view) {
  load_slots(in, config, view, "BVH8", "a BVH8", [](const Bvh8Node&) {});
}

template <bool AnyHit, bool Watertight>
bool Bvh8::traverse(TraceRay<AnyHit>& ray, Hit* hit, TraversalStats* stats) const {
  ATRACER_COUNT(stats, rays, 1);
  if (nodes_.empty()) return false;
  return traverse_from<AnyHit, Watertight>(0, ray, hit, stats);
}

template <bool AnyHit, bool Watertight>
bool Bvh8::traverse_from(std::uint32_t start, TraceRay<AnyHit>& ray, Hit* hit, TraversalStats* stats) const {
  // The pieces of box_traversal.h: the eight-slot slab test (closest hit's
  // one FMA a plane), the packs' leaf test, and the traverser with the
  // nearest-first order (closest hit) or slot order (any hit).
  const SlabRay<kW, !AnyHit> slab(box_ray<Watertight>(ray, box_), ray);
  const LanesFor<kPackWidth, Watertight> lanes(ray);
  float t_cull = ray.tmax * kCullPad;
  bool found = false;
  // Any hit's entries carry no distance (SlotStackEntry).
  using Entry = SlotStackEntry<AnyHit>;
  return traverse_boxes<AnyHit, kStackSize>(
      slot_entry<AnyHit>(start, 0, ray.tmin), t_cull, found,
      [](const Entry& e) ATRACER_INLINE_LAMBDA { return (e.ref & Bvh8Node::kLeafBit) != 0; },
      [&](const Entry& e) ATRACER_INLINE_LAMBDA {
        return test_leaf<AnyHit>(tris_, e.ref & ~Bvh8Node::kLeafBit, e.packs, lanes, ray, hit, found, t_cull, stats);
      },
      [&](Entry& e, Entry* stk, unsigned& sp) ATRACER_INLINE_LAMBDA {
        const Bvh8Node& q = nodes_[e.ref];
        simd::vfloat<kW> tn;
        const unsigned hits = slab.test(q, t_cull, tn);
        if (!hits) return false;
        auto make = [&](int c) ATRACER_INLINE_LAMBDA { return slot_entry<AnyHit>(q.child[c], q.packs[c], tn[c]); };
        if constexpr (AnyHit) e = slot_order(hits, make, stk, sp);
        else e = nearest_first(hits, make, stk, sp);
        return true;
      },
      stats);
}
ATRACER_TRAVERSAL_INSTANCES(Bvh8);
// traverse_from is also what bvh8_packet.cpp's packets finish with.
template bool Bvh8::traverse_from<false, false>(std::uint32_t, TraceRay<false>&, Hit*, TraversalStats*) const;
template bool Bvh8::traverse_from<false, true>(std::uint32_t, TraceRay<false>&, Hit*, TraversalStats*) const;
template bool Bvh8::traverse_from<true, false>(std::uint32_t, TraceRay<true>&, Hit*, TraversalStats*) const;
template bool Bvh8::traverse_from<true, true>(std::uint32_t, TraceRay<true>&, Hit*, TraversalStats*) const;

std::string Bvh8::describe() const {
  char buf[256];
  std::snprintf(buf, sizeof buf,
                "bvh8 (8-wide BVH, largest child adopted first): %zu-byte nodes, %zu nodes, %zu leaves in child slots, "
                "depth %u, %zu triangle packs of %d",
                sizeof(Bvh8Node), nodes_.size(), leaves_, depth_, tris_.pack_count(), kPackWidth);
  return buf;
}

}  // namespace atracer
