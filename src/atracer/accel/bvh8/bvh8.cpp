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

/// Traversal stack: each level pushes at most kW - 1 entries, and the wide
/// tree is no deeper than the binary one.
constexpr unsigned kStackSize = (kW - 1) * kBinaryStackSize + 1;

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

// Packets. The rays of a packet walk the tree together: an inner node tests
// its eight child boxes once for the whole packet, against interval bounds
// of the packet's rays, and a leaf tests each ray of the packet against its
// box (the per-ray slab test of traverse()'s any hit, (p - o) * inv, in
// either mode: closest hit's single rays use the FMA form) and then tests the
// triangles for the rays that enter it. The interval bounds are
// conservative by the monotonicity of rounding: where every ray of the packet
// has the same direction signs, a ray's entry distance (p - o) * inv is at
// least min(a * inv_min, a * inv_max) for a = p - (the origin bound that
// makes it least), and its exit distance at most the like maximum; so the
// packet enters every node that any of its rays enters, and each ray tests
// the triangles of every leaf whose box it enters. A packet whose rays
// differ in a direction sign, or have a zero direction component (an
// infinite inverse), goes ray by ray.
/// A packet's subtree with at most this many of its rays left goes ray by ray
/// (as Embree's hybrid traversal switches to single rays). Measured on the
/// bench's shadow packets (`bench --quick`, three alternating rounds) against
/// never switching: exploding-dragon 13.4 -> 13.95 Mrays/s, kitchen 26.4 ->
/// 26.7; 1, 3 and 4 gave the same within the noise, camera packets too.
constexpr int kSingleRays = 2;

template <bool AnyHit, bool Watertight>
bool Bvh8::trace_packet(Ray* rays, Hit* hits, std::uint8_t* occ, unsigned n, TraversalStats* stats) const {
  using F = simd::vfloat<kW>;
  using P = simd::vfloat<kPacket>;
  // The packet's rays in lanes: what box_ray() gives each ray (RayPrecomp:
  // the inverse direction, its sign, the origin, widened in watertight mode),
  // with the divisions and the checks made for all lanes at once. (Ray by
  // ray, the packet's set-up was about 12% of the shadow packets' time on
  // kitchen: 3 scalar divisions a ray.)
  alignas(64) float on[3][kPacket], of[3][kPacket], dir[3][kPacket], tmin[kPacket], tcull[kPacket];
  for (unsigned k = 0; k < static_cast<unsigned>(kPacket); ++k) {
    // Lanes past n repeat ray 0 and never enter a box (t_cull = -inf).
    const Ray& r = rays[k < n ? k : 0];
    if constexpr (Watertight) {
      const RayPrecomp rp = box_ray<Watertight>(r, box_);
      for (int a = 0; a < 3; ++a) {
        on[a][k] = rp.org_near[a];
        of[a][k] = rp.org_far[a];
      }
    } else {
      for (int a = 0; a < 3; ++a) on[a][k] = r.org[a];
    }
    for (int a = 0; a < 3; ++a) dir[a][k] = r.dir[a];
    tmin[k] = r.tmin;
    tcull[k] = k < n ? r.tmax * kCullPad : -kInfinity;
  }
  constexpr unsigned kAllLanes = (1u << kPacket) - 1u;
  int sign[3] = {0, 0, 0};
  P p_on[3], p_of[3], p_inv[3], p_ifar[3];
  for (int a = 0; a < 3; ++a) {
    const P d = P::load(dir[a]);
    p_inv[a] = P::broadcast(1.0f) / d;  // RayPrecomp's 1.0f / dir, lane by lane
    p_ifar[a] = p_inv[a] * P::broadcast(kSlabPad);
    p_on[a] = P::load(on[a]);
    p_of[a] = Watertight ? P::load(of[a]) : p_on[a];
    // A lane whose inverse or origin is not finite (a zero or -0 direction
    // component among them) or whose direction differs in sign from the
    // others: ray by ray instead. Among finite inverses the sign bit is the
    // direction's (RayPrecomp::sign).
    const P inf = P::broadcast(kInfinity);
    const unsigned finite = (simd::abs(p_inv[a]) < inf).bits() & (simd::abs(p_on[a]) < inf).bits() &
                            (simd::abs(p_of[a]) < inf).bits();
    if (finite != kAllLanes) return false;
    const unsigned negative = (d < P::broadcast(0.0f)).bits();
    if (negative != 0 && negative != kAllLanes) return false;
    sign[a] = negative ? 1 : 0;
  }
  const P p_tmin = P::load(tmin);
  const float tmin_min = simd::reduce_min(p_tmin);
  ATRACER_COUNT(stats, rays, n);
  const int near_row[3] = {sign[0], 2 + sign[1], 4 + sign[2]};
  // The packet's interval bounds: for a positive inverse the entry distance
  // is least at the largest origin and the exit greatest at the smallest; the
  // other way round for a negative one.
  F f_on[3], f_of[3], f_imin[3], f_imax[3], f_ifmin[3], f_ifmax[3];
  bool shared_origin = true;  // every ray from the same point (camera rays)
  for (int a = 0; a < 3; ++a) {
    const float on_lo = simd::reduce_min(p_on[a]), on_hi = simd::reduce_max(p_on[a]);
    const float of_lo = simd::reduce_min(p_of[a]), of_hi = simd::reduce_max(p_of[a]);
    shared_origin = shared_origin && on_lo == on_hi && of_lo == of_hi;
    f_on[a] = F::broadcast(sign[a] ? on_lo : on_hi);
    f_of[a] = F::broadcast(sign[a] ? of_hi : of_lo);
    f_imin[a] = F::broadcast(simd::reduce_min(p_inv[a]));
    f_imax[a] = F::broadcast(simd::reduce_max(p_inv[a]));
    f_ifmin[a] = F::broadcast(simd::reduce_min(p_ifar[a]));
    f_ifmax[a] = F::broadcast(simd::reduce_max(p_ifar[a]));
  }
  const F f_tmin = F::broadcast(tmin_min);
  unsigned active = n >= static_cast<unsigned>(kPacket) ? (1u << kPacket) - 1u : (1u << n) - 1u;
  float tcull_max = simd::reduce_max(P::load(tcull));
  bool found[kPacket] = {};

  // The rays of the packet that enter slot c of node q, and the least entry
  // distance among them: exactly traverse()'s slab test, per ray.
  auto slot_rays = [&](const Bvh8Node& q, unsigned c, unsigned mask, float& t_near) {
    P tn = p_tmin, tf = P::load(tcull);
    for (int a = 0; a < 3; ++a) {
      const P near_d = (P::broadcast(q.bounds[near_row[a]][c]) - p_on[a]) * p_inv[a];
      const P far_d = (P::broadcast(q.bounds[near_row[a] ^ 1][c]) - p_of[a]) * p_ifar[a];
      tn = simd::max(near_d, tn);
      tf = simd::min(far_d, tf);
    }
    const simd::vmask<kPacket> enter = tn <= tf;
    const unsigned m = enter.bits() & mask;
    if (m) t_near = simd::reduce_min(simd::select(enter, tn, P::broadcast(kInfinity)));
    return m;
  };

  // Each entry carries the rays that entered its box, and a leaf's its
  // parent and slot, whose box those rays are tested against again.
  struct Entry {
    std::uint32_t ref, parent_slot;
    float t_near;
    std::uint16_t packs, rays;
  };
  Entry stack[kStackSize];
  unsigned sp = 0;
  Entry cur{0, 0, tmin_min, 0, static_cast<std::uint16_t>(active)};
  for (;;) {
    ATRACER_COUNT(stats, nodes_visited, 1);
    if (cur.ref & Bvh8Node::kLeafBit) {
      // The rays that enter the leaf's box now. Any hit from several origins:
      // the slot test at the push already gave them, since a ray's t_cull
      // changes only when it is blocked, and then it leaves `active`.
      float t_near;
      unsigned enter = AnyHit && !shared_origin
                           ? cur.rays & active
                           : slot_rays(nodes_[cur.parent_slot >> 3], cur.parent_slot & 7u, cur.rays & active, t_near);
      bool changed = false;
      const std::uint32_t first = cur.ref & ~Bvh8Node::kLeafBit;
      while (enter) {
        const int k = simd::first_bit(enter);
        enter &= enter - 1;
        const LanesFor<kPackWidth, Watertight> lanes(rays[k]);
        const float before = tcull[k];
        if (test_leaf<AnyHit>(tris_, first, cur.packs, lanes, rays[k], AnyHit ? nullptr : &hits[k], found[k], tcull[k], stats)) {
          occ[k] = 1;
          active &= ~(1u << k);
          tcull[k] = -kInfinity;
        }
        changed |= tcull[k] != before;
      }
      if constexpr (AnyHit) {
        if (!active) return true;
      }
      if (changed) tcull_max = simd::reduce_max(P::load(tcull));
    } else if (const unsigned live = cur.rays & active; std::popcount(live) <= kSingleRays) {
      // Few rays left in this subtree: each goes on alone with traverse()'s
      // eight-slot test for one ray, where the packet would test every hit
      // slot against all sixteen lanes for them.
      for (unsigned b = live; b; b &= b - 1) {
        const int k = simd::first_bit(b);
        if constexpr (AnyHit) {
          if (traverse_from<true, Watertight>(cur.ref, rays[k], nullptr, stats)) {
            occ[k] = 1;
            active &= ~(1u << k);
            tcull[k] = -kInfinity;
          }
        } else {
          if (traverse_from<false, Watertight>(cur.ref, rays[k], &hits[k], stats)) found[k] = true;
          tcull[k] = rays[k].tmax * kCullPad;
        }
      }
      if constexpr (AnyHit) {
        if (!active) return true;
      }
      tcull_max = simd::reduce_max(P::load(tcull));
    } else {
      const Bvh8Node& q = nodes_[cur.ref];
      F tn = f_tmin, tf = F::broadcast(tcull_max);
      for (int a = 0; a < 3; ++a) {
        const F d_near = F::load(q.bounds[near_row[a]]) - f_on[a];
        const F d_far = F::load(q.bounds[near_row[a] ^ 1]) - f_of[a];
        tn = simd::max(simd::min(d_near * f_imin[a], d_near * f_imax[a]), tn);
        tf = simd::min(simd::max(d_far * f_ifmin[a], d_far * f_ifmax[a]), tf);
      }
      unsigned hit_slots = (tn <= tf).bits();
      if (hit_slots) {
        // As traverse(): the hit children farthest first onto the stack, the nearest taken.
        Entry* base = stack + sp;
        unsigned count = 0;
        do {
          const int c = simd::first_bit(hit_slots);
          hit_slots &= hit_slots - 1;
          Entry e{q.child[c], (cur.ref << 3) | static_cast<std::uint32_t>(c), tn[c], q.packs[c], cur.rays};
          // Rays from different origins: the interval bounds are loose (they
          // hold every ray from every origin of the packet), so each ray is
          // tested against the slot too, and only those that enter go on.
          // Measured on the bench's shadow packets against testing leaf slots
          // only at the leaf: 0.80x -> 0.86x Embree's rtcOccluded16 on
          // kitchen, 1.40x -> 1.55x on exploding-dragon; against no interval
          // test before it (each slot straight to the per-ray test): 0.55x
          // and 1.2x.
          if (!shared_origin) {
            const unsigned m = slot_rays(q, static_cast<unsigned>(c), cur.rays & active, e.t_near);
            if (!m) continue;
            e.rays = static_cast<std::uint16_t>(m);
          }
          unsigned j = count++;
          if constexpr (!AnyHit) {
            while (j > 0 && base[j - 1].t_near < e.t_near) {
              base[j] = base[j - 1];
              --j;
            }
          }
          base[j] = e;
        } while (hit_slots);
        if (count) {
          cur = base[count - 1];
          sp += count - 1;
          continue;
        }
      }
    }
    do {
      if (sp == 0) return true;
      cur = stack[--sp];
    } while (cur.t_near > tcull_max || !(cur.rays & active));
  }
}

template <bool AnyHit>
void Bvh8::batch(Ray* rays, Hit* hits, std::uint8_t* occ, std::size_t n, TraversalStats* stats) const {
  // A tail of a few rays is not worth a packet.
  constexpr std::size_t kFewest = 4;
  auto packet = [&](Ray* r, Hit* h, std::uint8_t* o, unsigned m) {
    if (m < kFewest || nodes_.empty()) return false;
    if constexpr (AnyHit) std::fill(o, o + m, std::uint8_t{0});
    return watertight_ ? trace_packet<AnyHit, true>(r, h, o, m, stats) : trace_packet<AnyHit, false>(r, h, o, m, stats);
  };
  auto one = [&](std::size_t i) {
    if constexpr (AnyHit) occ[i] = occluded(rays[i], stats) ? 1 : 0;
    else intersect(rays[i], hits[i], stats);
  };
  for (std::size_t base = 0; base < n; base += kPacket) {
    const auto m = static_cast<unsigned>(std::min<std::size_t>(kPacket, n - base));
    if (packet(rays + base, AnyHit ? nullptr : hits + base, AnyHit ? occ + base : nullptr, m)) continue;
    // Rays of several octants (a camera row where a direction component
    // changes sign, shadow rays about the light): a packet per octant.
    unsigned octant_rays[8] = {};
    for (unsigned k = 0; k < m; ++k) {
      const Vec3& d = rays[base + k].dir;
      octant_rays[(std::signbit(d.x) ? 1 : 0) | (std::signbit(d.y) ? 2 : 0) | (std::signbit(d.z) ? 4 : 0)] |= 1u << k;
    }
    for (unsigned members : octant_rays) {
      if (!members) continue;
      Ray r[kPacket];
      Hit h[kPacket];
      std::uint8_t o[kPacket];
      unsigned count = 0;
      for (unsigned b = members; b; b &= b - 1) {
        const std::size_t i = base + static_cast<unsigned>(simd::first_bit(b));
        r[count] = rays[i];
        if constexpr (!AnyHit) h[count] = hits[i];
        ++count;
      }
      if (packet(r, h, o, count)) {
        count = 0;
        for (unsigned b = members; b; b &= b - 1, ++count) {
          const std::size_t i = base + static_cast<unsigned>(simd::first_bit(b));
          if constexpr (AnyHit) {
            occ[i] = o[count];
          } else {
            rays[i] = r[count];
            hits[i] = h[count];
          }
        }
      } else {
        for (unsigned b = members; b; b &= b - 1) one(base + static_cast<unsigned>(simd::first_bit(b)));
      }
    }
  }
}

void Bvh8::intersect_batch(std::span<Ray> rays, std::span<Hit> hits, TraversalStats* stats) const {
  ATRACER_CHECK(hits.size() >= rays.size(), "intersect_batch: fewer hits than rays");
  batch<false>(rays.data(), hits.data(), nullptr, rays.size(), stats);
}

void Bvh8::occluded_batch(std::span<const Ray> rays, std::span<std::uint8_t> occluded, TraversalStats* stats) const {
  ATRACER_CHECK(occluded.size() >= rays.size(), "occluded_batch: fewer results than rays");
  // Any-hit traversal reads the rays only; trace_packet takes them by pointer, so a copy per packet.
  for (std::size_t base = 0; base < rays.size(); base += kPacket) {
    const std::size_t m = std::min<std::size_t>(kPacket, rays.size() - base);
    Ray copy[kPacket];
    std::copy(rays.begin() + static_cast<std::ptrdiff_t>(base), rays.begin() + static_cast<std::ptrdiff_t>(base + m), copy);
    batch<true>(copy, nullptr, occluded.data() + base, m, stats);
  }
}

std::string Bvh8::describe() const {
  char buf[256];
  std::snprintf(buf, sizeof buf,
                "bvh8 (8-wide BVH, largest child adopted first): %zu-byte nodes, %zu nodes, %zu leaves in child slots, "
                "depth %u, %zu triangle packs of %d",
                sizeof(Bvh8Node), nodes_.size(), leaves_, depth_, tris_.pack_count(), kPackWidth);
  return buf;
}

}  // namespace atracer
