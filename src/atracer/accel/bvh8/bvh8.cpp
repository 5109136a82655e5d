#include "atracer/accel/bvh8/bvh8.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>
#include <cstdio>

#include "atracer/accel/common/slot_nodes.h"
#include "atracer/util/error.h"

namespace atracer {
namespace {

constexpr int kW = Bvh8Node::kWidth;

}  // namespace

void Bvh8::build(const SceneView& scene, const BuildConfig& config) {
  take_config(config);
  make_prim_refs(scene, config.threads, scratch_.prims, scratch_.copy_for(scene), &scratch_.areas);
  BinaryTree& tree = tree_scratch_;
  BuildConfig c = config;
  c.bins = std::max(c.bins, kMinBins);
  build_binned_sah(scratch_.prims, c, tree, &scratch_, LeafRule{kPackWidth});
  tris_.clear(config.watertight);
  // Embree's slot order (see SlotOrder). Measured on bench --quick's rays,
  // one thread, two alternating rounds against the collapse's order, bvh8's
  // ratio to Embree: AO kitchen 1.00x -> 1.24x, sponza 0.88x -> 0.94x, the
  // dragon 1.17x (unchanged); shadow sponza 1.16x -> 1.20x, kitchen 1.19x
  // (unchanged); kitchen's shadow packets 0.86x -> 0.84x. The reverse order
  // (fewest first in the slots) was worse: AO kitchen 0.77x, shadow 1.08x.
  // Refined since (SlotOrder::most_cover_last): AO on sponza a further 1.11x.
  collapse_wide(tree, wide_scratch_, SlotOrder::most_cover_last, scratch_.areas);
  encode(tree, wide_scratch_);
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
  const auto triangles = static_cast<std::uint32_t>(view.triangle_count());
  load_tree(in, config, view, false, "the BVH8 nodes", /*index_leaves=*/false);
  if (triangles && nodes_.empty()) throw in.corrupt("a BVH8 over triangles has no nodes");
  LeafCheck<kPackWidth> leaves(in, tris_, triangles, /*each_once=*/true);
  depth_ = check_tree(in, nodes_.size(), kBinaryStackSize, [&](std::uint32_t k, auto&& child) {
    check_slots(in, nodes_[k], leaves, "BVH8", child);
  });
  leaves.finish(leaves_, true);
  box_ = nodes_.empty() ? BBox{} : node_box(nodes_[0]);
}

template <bool AnyHit, bool Watertight>
bool Bvh8::traverse(TraceRay<AnyHit>& ray, Hit* hit, TraversalStats* stats) const {
  ATRACER_COUNT(stats, rays, 1);
  if (nodes_.empty()) return false;
  return traverse_from<AnyHit, Watertight>(0, ray, hit, stats);
}

template <bool AnyHit, bool Watertight>
bool Bvh8::traverse_from(std::uint32_t start, TraceRay<AnyHit>& ray, Hit* hit, TraversalStats* stats) const {
  using F = simd::vfloat<kW>;
  const RayPrecomp rp = box_ray<Watertight>(ray, box_);
  const LanesFor<kPackWidth, Watertight> lanes(ray);
  // Closest hit's slab distances as one FMA a plane, p * inv - c, instead of
  // (p - o) * inv (a difference and a product). c is o * inv moved outward, up for entry
  // planes and down for exit planes, by a factor 1 +- 2^-21 (8 units of
  // rounding, u = 2^-24) chosen by the sign of o * inv, which is known before
  // the division: c_near = (o (1 +- 2^-21)) inv, c_far = ((o (1 -+ 2^-21))
  // pad) inv, so that c waits on the division no longer than the old form
  // did (a margin |o * inv| 2^-21 added after the product measured 0.93-0.98x
  // on AO rays: a longer chain before the first node).
  // Why the margin: p * inv - o * inv cancels where the origin is far from
  // the coordinates' origin and near the plane, and rounding o * inv errs by
  // up to u |o * inv|, an error relative to o and not to the distance, which
  // Ize's relative padding does not cover. c's own two or three roundings
  // take at most 3u of the 8u, so c_near >= o * inv (1 + 5u) and c_far <=
  // o * inv_far (1 - 4u) for the inv_far the test multiplies by, in
  // magnitude outward. Every entry distance is then at most (p - o) * inv,
  // and every exit distance at least (p - o) * inv_far, up to the relative
  // errors of the inverse, the padding's product and the FMA: three
  // roundings, as Ize's 1 + 2 gamma(3) on the exit planes assumes (the old
  // form had four). Where the FMA is not fused (simd::fmsub on a machine
  // without it), its product rounds too, by at most u (|o * inv| +
  // |(p - o) * inv|): the margin's slack and the padding cover the two
  // parts. (As in Ize's bound, for values above the denormals.) In space
  // the margin is 4-8 ulps of the origin's coordinate, so it adds no
  // measurable work. (Triangle boxes grown by a few ulps of their
  // coordinates, conservative_bounds(), hide the cancellation in most
  // scenes; the margin does not rely on them.)
  // A zero direction component (inv = +-inf) makes c infinite (or NaN where
  // o is 0), and a plane's distance NaN, or infinite only for a box wholly
  // on one side of the ray's plane, beyond 0 from o: NaN distances never win
  // min/max, so that axis accepts the other boxes (the old form rejected
  // those beside the ray's plane there): conservative, and rare in practice.
  // Measured against the old form (bench/ab_structures.py, 5 rounds, the
  // six bench-quick scenes): see docs/results/bvh8.md.
  const F inv[3] = {F::broadcast(rp.inv_dir.x), F::broadcast(rp.inv_dir.y), F::broadcast(rp.inv_dir.z)};
  // The exit planes' factor with Ize's padding folded in.
  const F inv_far[3] = {F::broadcast(rp.inv_dir.x * kSlabPad), F::broadcast(rp.inv_dir.y * kSlabPad),
                        F::broadcast(rp.inv_dir.z * kSlabPad)};
  // o (1 + 2^-21 sgn(o inv)) = o + |o| 2^-21 sgn(d), without a branch on
  // the signs (a branch on them cost AO rays up to 1.25x: their signs are
  // random); |o| 2^-21 is exact, so gn and gf carry one rounding each, gf
  // another for the padding.
  // Any hit keeps the old form, (p - o) * inv: with the FMA form its rays,
  // shorter, paid more for the set-up than they gained (AO 0.94-0.99x,
  // shadow 0.95-0.99x). There c_near and c_far hold the origin.
  F c_near[3], c_far[3];
  for (int a = 0; a < 3; ++a) {
    if constexpr (AnyHit) {
      c_near[a] = F::broadcast(rp.org_near[a]);
      c_far[a] = F::broadcast(rp.org_far[a]);
    } else {
      const float k = std::copysign(0x1p-21f, ray.dir[a]);
      const float gn = rp.org_near[a] + std::fabs(rp.org_near[a]) * k;
      const float gf = (rp.org_far[a] - std::fabs(rp.org_far[a]) * k) * kSlabPad;
      c_near[a] = F::broadcast(gn * rp.inv_dir[a]);
      c_far[a] = F::broadcast(gf * rp.inv_dir[a]);
    }
  }
  const int near_row[3] = {rp.sign[0], 2 + rp.sign[1], 4 + rp.sign[2]};
  const F tmin = F::broadcast(ray.tmin);
  float t_cull = ray.tmax * kCullPad;

  // Any hit's entries carry no distance (SlotStackEntry).
  using Entry = SlotStackEntry<AnyHit>;
  constexpr auto entry = slot_entry<AnyHit>;
  Entry stack[kStackSize];
  unsigned sp = 0;
  Entry cur = entry(start, 0, ray.tmin);
  bool found = false;

  for (;;) {
    ATRACER_COUNT(stats, nodes_visited, 1);
    if (cur.ref & Bvh8Node::kLeafBit) {
      if (test_leaf<AnyHit>(tris_, cur.ref & ~Bvh8Node::kLeafBit, cur.packs, lanes, ray, hit, found, t_cull, stats))
        return true;
    } else {
      const Bvh8Node& q = nodes_[cur.ref];
      // Eight slab tests at once; a NaN distance (ray in a face plane) never wins min/max.
      F tn = tmin, tf = F::broadcast(t_cull);
      for (int a = 0; a < 3; ++a) {
        F n, f;
        if constexpr (AnyHit) {
          n = (F::load(q.bounds[near_row[a]]) - c_near[a]) * inv[a];
          f = (F::load(q.bounds[near_row[a] ^ 1]) - c_far[a]) * inv_far[a];
        } else {
          n = simd::fmsub(F::load(q.bounds[near_row[a]]), inv[a], c_near[a]);
          f = simd::fmsub(F::load(q.bounds[near_row[a] ^ 1]), inv_far[a], c_far[a]);
        }
        tn = simd::max(n, tn);
        tf = simd::min(f, tf);
      }
      unsigned hits = (tn <= tf).bits();
      if (hits) {
        int c = simd::first_bit(hits);
        hits &= hits - 1;
        if (!hits) {  // one child: go on without the stack
          cur = entry(q.child[c], q.packs[c], tn[c]);
          continue;
        }
        if constexpr (AnyHit) {
          // Any hit needs no distance order: push the hit children but the
          // last and go on with the last (Embree's order). Measured on AO
          // rays against going on with the first: 0.80x -> 0.96x Embree on
          // kitchen (5.92 against 6.84 nodes per ray), 0.80x -> 0.87x on
          // sponza. Slots sorted by area either way, testing the hit leaves
          // first, or sorting by distance as closest hit does all measured
          // no better or worse.
          stack[sp++] = entry(q.child[c], q.packs[c], 0.0f);
          for (;;) {
            c = simd::first_bit(hits);
            hits &= hits - 1;
            if (!hits) break;
            stack[sp++] = entry(q.child[c], q.packs[c], 0.0f);
          }
          cur = entry(q.child[c], q.packs[c], 0.0f);
        } else {
          // Closest hit: the hit children sorted farthest first onto the
          // stack (insertion sort of at most eight); the nearest is taken.
          if (!(hits & (hits - 1))) {  // two: one compare
            const int c2 = simd::first_bit(hits);
            Entry a{q.child[c], q.packs[c], tn[c]}, b{q.child[c2], q.packs[c2], tn[c2]};
            if (b.t_near < a.t_near) std::swap(a, b);
            stack[sp++] = b;
            cur = a;
            continue;
          }
          Entry* base = stack + sp;
          unsigned n = 0;
          hits |= 1u << c;
          do {
            c = simd::first_bit(hits);
            hits &= hits - 1;
            const Entry e{q.child[c], q.packs[c], tn[c]};
            unsigned j = n++;
            while (j > 0 && base[j - 1].t_near < e.t_near) {
              base[j] = base[j - 1];
              --j;
            }
            base[j] = e;
          } while (hits);
          cur = base[n - 1];
          sp += n - 1;
        }
        continue;
      }
    }
    // Pop the next entry still in front of the nearest hit.
    if constexpr (AnyHit) {
      if (sp == 0) return false;
      cur = stack[--sp];
    } else {
      do {
        if (sp == 0) return found;
        cur = stack[--sp];
      } while (cur.t_near > t_cull);
    }
  }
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
