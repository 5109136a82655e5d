#pragma once
/// \file The box family's traversal (bvh, sbvh, bvh8) in the pieces Embree's
/// kernels are made of: a node intersector (which children a ray enters and
/// where: SlabRay for the SoA child boxes of sbvh's and bvh8's nodes), the
/// traverser (traverse_boxes: the stack, and the pop that culls entries
/// behind the nearest hit), the child orders it descends in
/// (nearest_first, slot_order; sbvh adds DHK08's), and the primitive
/// intersector, the structure's leaf test (test_leaf for packs). The
/// interval structures share interval.h's descend_ordered the same way.
#include <cmath>
#include <cstdint>
#include <utility>

#include "atracer/core/ray.h"
#include "atracer/simd/simd.h"
#include "atracer/util/force_inline.h"

namespace atracer {

/// A ray's slab test of W child boxes stored as rows (bounds[6][W]: lo and hi
/// of x, y, z): the children entered within [tmin, t_cull] and their entry
/// distances. A NaN distance (a ray in a face plane) never wins min/max.
///
/// Fma = false: (p - o) * inv per plane, Ize's padding folded into the exit
/// planes' inverse: (hi - o) * (inv * pad) has the same four roundings as
/// ((hi - o) * inv) * pad, one multiply fewer per node.
///
/// Fma = true (bvh8's closest hit): one FMA a plane, p * inv - c, instead of
/// (p - o) * inv (a difference and a product). c is o * inv moved outward, up
/// for entry planes and down for exit planes, by a factor 1 +- 2^-21 (8 units
/// of rounding, u = 2^-24) chosen by the sign of o * inv, which is known
/// before the division: c_near = (o (1 +- 2^-21)) inv, c_far = ((o (1 -+
/// 2^-21)) pad) inv, so that c waits on the division no longer than the old
/// form did (a margin |o * inv| 2^-21 added after the product measured
/// 0.93-0.98x on AO rays: a longer chain before the first node).
/// Why the margin: p * inv - o * inv cancels where the origin is far from the
/// coordinates' origin and near the plane, and rounding o * inv errs by up to
/// u |o * inv|, an error relative to o and not to the distance, which Ize's
/// relative padding does not cover. c's own two or three roundings take at
/// most 3u of the 8u, so c_near >= o * inv (1 + 5u) and c_far <= o * inv_far
/// (1 - 4u) for the inv_far the test multiplies by, in magnitude outward.
/// Every entry distance is then at most (p - o) * inv, and every exit
/// distance at least (p - o) * inv_far, up to the relative errors of the
/// inverse, the padding's product and the FMA: three roundings, as Ize's 1 +
/// 2 gamma(3) on the exit planes assumes (the old form had four). Where the
/// FMA is not fused (simd::fmsub on a machine without it), its product rounds
/// too, by at most u (|o * inv| + |(p - o) * inv|): the margin's slack and the
/// padding cover the two parts. (As in Ize's bound, for values above the
/// denormals.) In space the margin is 4-8 ulps of the origin's coordinate, so
/// it adds no measurable work. (Triangle boxes grown by a few ulps of their
/// coordinates, conservative_bounds(), hide the cancellation in most scenes;
/// the margin does not rely on them.) A zero direction component (inv =
/// +-inf) makes c infinite (or NaN where o is 0), and a plane's distance NaN,
/// or infinite only for a box wholly on one side of the ray's plane, beyond 0
/// from o: NaN distances never win min/max, so that axis accepts the other
/// boxes (the old form rejected those beside the ray's plane there):
/// conservative, and rare in practice. Any hit keeps the old form: with the
/// FMA form its rays, shorter, paid more for the set-up than they gained (AO
/// 0.94-0.99x, shadow 0.95-0.99x). See docs/results/bvh8.md.
template <int W, bool Fma>
struct SlabRay {
  using F = simd::vfloat<W>;
  F inv[3], inv_far[3];
  F c_near[3], c_far[3];  ///< Fma: o * inv moved outward; else the origin (org_near, org_far).
  int near_row[3];
  F tmin;

  SlabRay(const RayPrecomp& rp, const Ray& ray) : tmin(F::broadcast(ray.tmin)) {
    for (int a = 0; a < 3; ++a) {
      inv[a] = F::broadcast(rp.inv_dir[a]);
      inv_far[a] = F::broadcast(rp.inv_dir[a] * kSlabPad);
      if constexpr (Fma) {
        // o (1 + 2^-21 sgn(o inv)) = o + |o| 2^-21 sgn(d), without a branch on
        // the signs (a branch on them cost AO rays up to 1.25x: their signs are
        // random); |o| 2^-21 is exact, so gn and gf carry one rounding each, gf
        // another for the padding.
        const float k = std::copysign(0x1p-21f, ray.dir[a]);
        const float gn = rp.org_near[a] + std::fabs(rp.org_near[a]) * k;
        const float gf = (rp.org_far[a] - std::fabs(rp.org_far[a]) * k) * kSlabPad;
        c_near[a] = F::broadcast(gn * rp.inv_dir[a]);
        c_far[a] = F::broadcast(gf * rp.inv_dir[a]);
      } else {
        c_near[a] = F::broadcast(rp.org_near[a]);
        c_far[a] = F::broadcast(rp.org_far[a]);
      }
    }
    for (int a = 0; a < 3; ++a) near_row[a] = 2 * a + rp.sign[a];
  }

  /// The mask of the children of `q` the ray enters within [tmin, t_cull]; `tn` their entry distances.
  template <class Node>
  ATRACER_INLINE unsigned test(const Node& q, float t_cull, F& tn) const {
    return test_rows([&](int row) ATRACER_INLINE_LAMBDA { return F::load(q.bounds[row]); }, t_cull, tn);
  }
  /// test() of the boxes whose row r (bounds[r] of a node) is row(r): a
  /// motion-blur node's boxes lerped to the ray's time (bvh8_mb.cpp).
  template <class Row>
  ATRACER_INLINE unsigned test_rows(Row&& row, float t_cull, F& tn) const {
    tn = tmin;
    F tf = F::broadcast(t_cull);
    for (int a = 0; a < 3; ++a) {
      F n, f;
      if constexpr (Fma) {
        n = simd::fmsub(row(near_row[a]), inv[a], c_near[a]);
        f = simd::fmsub(row(near_row[a] ^ 1), inv_far[a], c_far[a]);
      } else {
        n = (row(near_row[a]) - c_near[a]) * inv[a];
        f = (row(near_row[a] ^ 1) - c_far[a]) * inv_far[a];
      }
      tn = simd::max(n, tn);
      tf = simd::min(f, tf);
    }
    return (tn <= tf).bits();
  }
};

/// Inserts `e` among base[0, count) (kept farthest first, by t_near) and
/// counts it: the order a closest-hit traversal pushes children in, so that
/// the nearest, base[count - 1], is taken next. Insertion sort: a node has at
/// most eight children.
template <class Entry>
ATRACER_INLINE void insert_by_distance(Entry* base, unsigned& count, const Entry& e) {
  unsigned j = count++;
  while (j > 0 && base[j - 1].t_near < e.t_near) {
    base[j] = base[j - 1];
    --j;
  }
  base[j] = e;
}

/// Closest hit's child order: of the children in `hits` (bit c: child c,
/// whose entry is make(c)), the others onto the stack farthest first, and
/// the nearest returned to go on with. One child needs no stack, two one
/// compare (ties keep the lower slot first).
template <class Entry, class Make>
ATRACER_INLINE Entry nearest_first(unsigned hits, Make&& make, Entry* stack, unsigned& sp) {
  int c = simd::first_bit(hits);
  hits &= hits - 1;
  if (!hits) return make(c);
  if (!(hits & (hits - 1))) {
    Entry a = make(c), b = make(simd::first_bit(hits));
    if (b.t_near < a.t_near) std::swap(a, b);
    stack[sp++] = b;
    return a;
  }
  Entry* base = stack + sp;
  unsigned n = 0;
  hits |= 1u << c;
  do {
    c = simd::first_bit(hits);
    hits &= hits - 1;
    insert_by_distance(base, n, make(c));
  } while (hits);
  sp += n - 1;
  return base[n - 1];
}

/// Any hit's child order: no distances; the children in `hits` but the last
/// onto the stack in slot order, and the last returned to go on with
/// (Embree's order). Measured on bvh8's AO rays against going on with the
/// first: 0.80x -> 0.96x Embree on kitchen (5.92 against 6.84 nodes per ray),
/// 0.80x -> 0.87x on sponza; on sbvh against its DHK08 order 0.55x -> 0.72x
/// Embree on exploding-dragon, 0.41x -> 0.47x on kitchen.
template <class Entry, class Make>
ATRACER_INLINE Entry slot_order(unsigned hits, Make&& make, Entry* stack, unsigned& sp) {
  int c = simd::first_bit(hits);
  hits &= hits - 1;
  if (!hits) return make(c);
  // In this shape (the first push out of the loop) the compiler keeps the
  // entries in general registers; a single loop built them in vector ones
  // and spilled (bvh8 and sbvh any hit 0.93-0.97x, bench/ab_structures.py).
  stack[sp++] = make(c);
  for (;;) {
    c = simd::first_bit(hits);
    hits &= hits - 1;
    if (!hits) return make(c);
    stack[sp++] = make(c);
  }
}

/// The traverser: depth first from `cur` with an explicit stack of
/// StackSize entries (room for the deepest tree the structure allows; the
/// stack is the traverser's own, so that the compiler addresses it from the
/// stack pointer: a stack passed in took a register, and the node test
/// spilled one of its row offsets, any hit 0.94-0.98x). For each entry,
/// is_leaf(e); a leaf is tested by leaf(e), which returns true to stop (any
/// hit found; closest hit tightens `t_cull` and sets `found` instead); an
/// inner node by inner(e, stack, sp), which tests its children, pushes those
/// to visit later, and returns whether one was entered (then written to `e`
/// to go on with). When neither goes on, the next entry is popped, closest
/// hit skipping those that start beyond `t_cull`. Returns the any-hit answer,
/// or whether a closest hit was found.
template <bool AnyHit, unsigned StackSize, class Entry, class IsLeaf, class Leaf, class Inner>
ATRACER_INLINE bool traverse_boxes(Entry cur, const float& t_cull, const bool& found, IsLeaf&& is_leaf, Leaf&& leaf,
                                   Inner&& inner, [[maybe_unused]] TraversalStats* stats) {
  Entry stack[StackSize];
  unsigned sp = 0;
  for (;;) {
    ATRACER_COUNT(stats, nodes_visited, 1);
    if (is_leaf(cur)) {
      if (leaf(cur)) return true;
    } else if (inner(cur, stack, sp)) {
      continue;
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

}  // namespace atracer
