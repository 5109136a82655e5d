/// \file Bvh8's packets (trace_packet, the batch entry points): the rays of
/// a batch in packets of kPacket that walk the tree together. Single rays
/// and the tree itself are bvh8.cpp.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <span>

#include "atracer/accel/bvh8/bvh8.h"
#include "atracer/accel/common/box_traversal.h"
#include "atracer/accel/common/slot_nodes.h"
#include "atracer/util/error.h"

namespace atracer {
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
  using F = simd::vfloat<Bvh8Node::kWidth>;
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
        // As traverse(): the hit children farthest first onto the stack (box_traversal.h), the nearest taken.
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
          if constexpr (AnyHit) base[count++] = e;
          else insert_by_distance(base, count, e);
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

}  // namespace atracer
