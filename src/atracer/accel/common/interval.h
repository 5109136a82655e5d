#pragma once
/// \file Helpers for traversals that clip a ray interval against planes
/// (BIH, SBIH, SBIH2, kd-tree), conservative in float like the slab test.
///
/// Entry distances are computed plainly, (p - o) * inv; exit distances as
/// (p - o) * (inv * kSlabPad), Ize's form (2013), which sbvh's and bvh8's
/// box tests use too. A ray interval is the largest entry distance against
/// the smallest exit distance over every plane on its path (tmin and the
/// cull distance among them), exactly the slab test's max-of-entries <=
/// min-of-exits, so Ize's bound carries over: each distance has at most four
/// relative roundings, and the exit side's padding of 2 gamma(3) covers both
/// sides. It needs distances >= 0 where they decide, which holds: tmin >= 0
/// (ray_is_traceable), and the sign of p - o, hence of the distance, is exact.
/// The kd-tree's split (pad_up / pad_down of one distance) pads both sides.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "atracer/core/ray.h"
#include "atracer/util/force_inline.h"

namespace atracer {

/// t moved up by the slab-test padding (a bound that must not shrink the interval from above).
inline float pad_up(float t) { return t >= 0.0f ? t * kSlabPad : t * (2.0f - kSlabPad); }
/// t moved down by the same amount (a lower bound).
inline float pad_down(float t) { return t >= 0.0f ? t * (2.0f - kSlabPad) : t * kSlabPad; }
/// a < b ? a : b: a NaN bound (origin in the plane, ray parallel to it) leaves b unchanged.
inline float min_bound(float a, float b) { return a < b ? a : b; }
inline float max_bound(float a, float b) { return a > b ? a : b; }

/// Clips [tn, tf] to the scene box (closed); false when the ray misses it.
/// Always inlined: as a call it was 4% of an sbih2 frame (sbih2 primary rays 1.08-1.10x inlined).
ATRACER_INLINE bool clip_to_box(const BBox& b, const RayPrecomp& r, float& tn, float& tf) {
  for (int a = 0; a < 3; ++a) {
    const float lo = r.sign[a] ? b.hi[a] : b.lo[a];
    const float hi = r.sign[a] ? b.lo[a] : b.hi[a];
    tn = max_bound((lo - r.org_near[a]) * r.inv_dir[a], tn);
    tf = min_bound((hi - r.org_far[a]) * (r.inv_dir[a] * kSlabPad), tf);
  }
  return tn <= tf;
}

}  // namespace atracer

#include "atracer/simd/simd.h"

namespace atracer {

/// Clips the ray interval [tn, tf] to N intervals [lo_c, hi_c] on axis a at
/// once (N = 4, 8, 16); returns the lanes whose clipped interval is not
/// empty. Watertight: entry planes from r.org_near, exit planes from
/// r.org_far (else both r.org, which they equal, in one register). Exit
/// distances carry Ize's padding (see the file comment); padding each side
/// on its own (a select and two multiplies per side) cost sbih2 4-12%.
template <bool Watertight, int N>
inline unsigned clip_intervals(simd::vfloat<N> lo, simd::vfloat<N> hi, const RayPrecomp& r, int a, float tn, float tf,
                               simd::vfloat<N>& tn_out, simd::vfloat<N>& tf_out) {
  using F = simd::vfloat<N>;
  const bool negative = r.sign[a] != 0;
  const F iv = F::broadcast(r.inv_dir[a]);
  const F on = F::broadcast(Watertight ? r.org_near[a] : r.org[a]);
  const F of = Watertight ? F::broadcast(r.org_far[a]) : on;
  const F iv_far = F::broadcast(r.inv_dir[a] * kSlabPad);
  const F t_enter = ((negative ? hi : lo) - on) * iv, t_exit = ((negative ? lo : hi) - of) * iv_far;
  // max(x, bound) with x first: a NaN x (origin in the plane) keeps the bound.
  tn_out = simd::max(t_enter, F::broadcast(tn));
  tf_out = simd::min(t_exit, F::broadcast(tf));
  return (tn_out <= tf_out).bits();
}

}  // namespace atracer

#include "atracer/accel/common/traversal.h"
#include "atracer/util/aligned.h"
#include "atracer/util/error.h"
#include "atracer/util/force_inline.h"

namespace atracer {

/// One entry of an interval traversal: what `ref` and `aux` name is the
/// structure's business (a node index; SBIH2: a leaf slot and its packs), and
/// [tn, tf] is the ray interval clipped to it.
/// No default member values: they would make every traversal clear its
/// whole stack (a memset per ray).
struct IntervalEntry {
  std::uint32_t ref, aux;
  float tn, tf;
  /// Field by field: a whole-struct copy made GCC keep the loop's current
  /// entry in memory, not in registers (a 10-25% slower traversal).
  ATRACER_INLINE void take(const IntervalEntry& e) {
    ref = e.ref;
    aux = e.aux;
    tn = e.tn;
    tf = e.tf;
  }
};

/// What a structure's node step tells traverse_intervals: go on with the
/// entry it left in `cur`, pop the next entry, or test a leaf's packs.
struct IntervalStep {
  static constexpr std::uint32_t kDescend = ~0u, kPop = ~0u - 1;
  std::uint32_t first, packs;
  static IntervalStep descend() { return {0, kDescend}; }
  static IntervalStep pop() { return {0, kPop}; }
  static IntervalStep leaf(std::uint32_t first, std::uint32_t packs) { return {first, packs}; }
};

/// The one traversal of the interval structures (BIH, kd-tree, SBIH, SBIH2),
/// after madmann91/bvh's traverse_top_down: the ray is clipped to the scene
/// box, then `step(rp, cur, stack, sp)` decodes the node `cur` names. For an
/// inner node it clips the children's intervals, pushes the far ones and
/// leaves the nearest in `cur` (descend), or finds none (pop); for a leaf it
/// names the packs. Popped entries are clipped to the current hit first.
/// StackSize bounds the entries a path can push. Leaves are tested from
/// `tris` (PackedTriangles or IndexedLeaves).
template <bool AnyHit, bool Watertight, unsigned StackSize, class Tris, class Step>
inline bool traverse_intervals_over(const BBox& box, const Tris& tris, TraceRay<AnyHit>& ray, Hit* hit, TraversalStats* stats, Step& step) {
  constexpr int W = Tris::kWidth;
  const RayPrecomp rp = box_ray<Watertight>(ray, box);
  const LanesFor<W, Watertight> lanes(ray);
  float t_cull = ray.tmax * kCullPad;
  float tn = ray.tmin, tf = t_cull;  // not cur's own fields: their address would keep cur in memory
  if (!clip_to_box(box, rp, tn, tf)) return false;
  IntervalEntry cur{0, 0, tn, tf};
  IntervalEntry stack[StackSize];
  unsigned sp = 0;
  bool found = false;
  for (;;) {
    ATRACER_COUNT(stats, nodes_visited, 1);
    const IntervalStep s = step(rp, cur, stack, sp);
    if (s.packs == IntervalStep::kDescend) continue;
    if (s.packs != IntervalStep::kPop && test_leaf<AnyHit>(tris, s.first, s.packs, lanes, ray, hit, found, t_cull, stats)) return true;
    do {
      if (sp == 0) return found;
      cur.take(stack[--sp]);
      cur.tf = std::min(cur.tf, t_cull);
    } while (!(cur.tn <= cur.tf));
  }
}

/// The traversal over the leaves' stored packs, or with LeafLayout::index
/// over packs gathered from the scene (one loop compiled for each; the
/// layout is picked once per ray).
template <bool AnyHit, bool Watertight, unsigned StackSize, int W, class Step>
inline bool traverse_intervals(bool empty_tree, const BBox& box, const PackedTriangles<W>& tris, TraceRay<AnyHit>& ray, Hit* hit,
                               TraversalStats* stats, Step&& step) {
  ATRACER_COUNT(stats, rays, 1);
  if (empty_tree) return false;
  if (tris.indexed()) return traverse_intervals_over<AnyHit, Watertight, StackSize>(box, tris.indexed_leaves(), ray, hit, stats, step);
  return traverse_intervals_over<AnyHit, Watertight, StackSize>(box, tris, ray, hit, stats, step);
}

/// A binary node's split of [cur.tn, cur.tf] (BIH, kd-tree): the near child
/// (below the planes when moving up the axis) ends at `near_exit`, measured
/// from org_far, and the far child starts at `far_entry`, from org_near.
/// Each bound is padded outward; a NaN distance (origin in the plane, ray
/// parallel to it) keeps the interval's bound, so both children are visited.
/// Visits the near child, pushing the far one when both are hit.
/// descend_split gets the two bounds already made.
ATRACER_INLINE IntervalStep descend_split(std::uint32_t near_child, std::uint32_t far_child, float near_tf, float far_tn, IntervalEntry& cur,
                                  IntervalEntry* stack, unsigned& sp) {
  const bool near_ok = cur.tn <= near_tf, far_ok = far_tn <= cur.tf;
  if (near_ok && far_ok) {
    stack[sp++] = {far_child, 0, far_tn, cur.tf};
    cur.ref = near_child;
    cur.tf = near_tf;
  } else if (near_ok) {
    cur.ref = near_child;
    cur.tf = near_tf;
  } else if (far_ok) {
    cur.ref = far_child;
    cur.tn = far_tn;
  } else {
    return IntervalStep::pop();
  }
  return IntervalStep::descend();
}
ATRACER_INLINE IntervalStep descend_two(const RayPrecomp& rp, int a, float near_exit, float far_entry, std::uint32_t near_child,
                                std::uint32_t far_child, IntervalEntry& cur, IntervalEntry* stack, unsigned& sp) {
  const float near_tf = min_bound((near_exit - rp.org_far[a]) * (rp.inv_dir[a] * kSlabPad), cur.tf);
  const float far_tn = max_bound((far_entry - rp.org_near[a]) * rp.inv_dir[a], cur.tn);
  return descend_split(near_child, far_child, near_tf, far_tn, cur, stack, sp);
}

/// An interval node's children, ordered along its axis, after
/// clip_intervals: the hit lanes are pushed far to near, except the nearest,
/// which is left in `cur` (no push and pop through memory: sbih2's rays
/// 1.07-1.23x faster). `make(c, e)` fills lane c's ref and aux (every hit
/// lane is entered; sbih2's empty slots, never hit, would test no packs).
/// W <= 8 tests each lane's bit in a fixed order,
/// one loop per direction, W = 16 walks the hit bits (each the faster there:
/// walking them cost sbih2 0.80x on kitchen, testing 16 bits cost sbih2x16
/// up to 0.91x; one loop for both directions, 0.91-0.96x). The structures'
/// step and `make` lambdas are ATRACER_INLINE_LAMBDA: GCC's own choice left
/// the step a call for some shapes of this function (0.6-0.8x).
template <int W, class Make>
ATRACER_INLINE IntervalStep descend_ordered(unsigned hits, bool negative, const simd::vfloat<W>& ctn, const simd::vfloat<W>& ctf,
                                    IntervalEntry& cur, IntervalEntry* stack, unsigned& sp, Make&& make) {
  // Lane c's entry, pushed, or left in cur if it is the nearest (then true).
  auto enter = [&](int c, bool nearest) ATRACER_INLINE_LAMBDA {
    IntervalEntry e;
    e.aux = 0;
    make(c, e);
    e.tn = ctn[c];
    e.tf = ctf[c];
    if (nearest) {
      cur.take(e);
      return true;
    }
    stack[sp++] = e;
    return false;
  };
  if constexpr (W <= 8) {
    if (negative) {
      for (int c = 0; c < W; ++c) {
        if (!(hits & (1u << c))) continue;
        if (enter(c, (hits >> (c + 1)) == 0)) return IntervalStep::descend();
      }
    } else {
      for (int c = W - 1; c >= 0; --c) {
        if (!(hits & (1u << c))) continue;
        if (enter(c, (hits & ((1u << c) - 1)) == 0)) return IntervalStep::descend();
      }
    }
  } else {
    // Negative: lane 0 is the farthest, so the lowest bit goes first.
    for (unsigned h = hits; h;) {
      const int c = negative ? __builtin_ctz(h) : 31 - __builtin_clz(h);
      h &= ~(1u << c);
      if (enter(c, h == 0)) return IntervalStep::descend();
    }
  }
  return IntervalStep::pop();  // no lane hit
}

/// The sweep behind refit of the interval structures (BIH, SBIH, SBIH2):
/// every inner node's child boxes from the leaves up, as one reverse pass
/// over the node array (children follow their parents: the builders' order,
/// and check_tree's rule for loaded files), each inner node's box kept in
/// `boxes` (working memory, sized once) for its parent. `inner(k)`: whether
/// node k is an inner node; `child(k, c, box)` names child c of inner node k:
/// an inner node's index, or kLeafChild after putting the leaf's box in `box`
/// (and counting it in the SAH); `set(k, c, box)` writes the planes child c's
/// box gives node k. Inner boxes go into `sah`. Returns node 0's box, which
/// must be an inner node. (It replaced a post-order walk on a fixed stack,
/// whose frame traffic made it about 40% of an SBIH2 refit in perf.)
inline constexpr std::uint32_t kLeafChild = ~0u;
template <int Arity, class Inner, class Child, class Set>
inline BBox sweep_reverse(std::size_t node_count, std::vector<BBox>& boxes, SahSum& sah, Inner&& inner, Child&& child,
                          Set&& set) {
  reserve_huge(boxes, node_count);  // a first sweep's faults by 2 MiB (util/aligned.h)
  boxes.resize(node_count);
  for (std::size_t k = node_count; k-- > 0;) {
    const auto i = static_cast<std::uint32_t>(k);
    if (!inner(i)) continue;
    BBox acc;
    for (int c = 0; c < Arity; ++c) {
      BBox b;
      const std::uint32_t j = child(i, c, b);
      if (j != kLeafChild) b = boxes[j];
      set(i, c, b);
      acc.extend(b);
    }
    boxes[k] = acc;
    sah.inner(acc);
  }
  return boxes[0];
}


}  // namespace atracer
