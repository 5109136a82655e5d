/// \file TwoLevel's batches: the top level walked once for up to kBatch
/// rays, then each instance's rays traced together through its mesh's
/// batch call.
#include "atracer/accel/two_level/two_level.h"

#include <algorithm>
#include <bit>
#include <new>
#include <utility>

#include "atracer/accel/common/box_traversal.h"
#include "atracer/accel/common/slot_nodes.h"
#include "atracer/accel/common/traversal.h"

namespace atracer {

namespace {

/// Whether the ray may enter `b` within (tmin, t_cull]: a slab test with
/// slack (a ray it cannot decide, through a slab's plane with a zero
/// direction component, may), so that only rays that clearly miss are cut.
bool may_enter(const Ray& r, const BBox& b, float t_cull) {
  float t0 = r.tmin, t1 = t_cull;
  for (int a = 0; a < 3; ++a) {
    const float inv = 1.0f / r.dir[a];
    float tn = (b.lo[a] - r.org[a]) * inv, tf = (b.hi[a] - r.org[a]) * inv;
    if (!(tn <= tf)) std::swap(tn, tf);
    if (!(tn <= tf)) continue;  // NaN: undecided
    t0 = std::max(t0, tn);
    t1 = std::min(t1, tf);
  }
  return t0 <= t1 * (1 + 0x1p-16f) + 0x1p-100f;
}

}  // namespace

template <bool Watertight>
void TwoLevel::collect(const Ray* rays, std::size_t n, std::uint32_t active, Gather& g, TraversalStats* stats) const {
  // Closest hit's boxes (entries carry their distance), never culled by a hit.
  constexpr int kW = Bvh8Node::kWidth;
  constexpr unsigned kStackSize = (kW - 1) * kBinaryStackSize + 1;
  using Slab = SlabRay<kW, false>;
  alignas(Slab) unsigned char storage[kBatch * sizeof(Slab)];
  const Slab* slab[kBatch];
  float t_cull[kBatch];
  for (std::size_t j = 0; j < n; ++j) {
    slab[j] = new (storage + j * sizeof(Slab)) Slab(box_ray<Watertight>(rays[j], box_), rays[j]);  // trivially destructible
    t_cull[j] = rays[j].tmax * kCullPad;
  }
  struct Item {
    std::uint32_t node, rays;
  };
  Item stack[kStackSize];
  unsigned sp = 0;
  stack[sp++] = {0, active & (n >= 32 ? ~0u : (1u << n) - 1)};
  if (stack[0].rays == 0) return;
  while (sp) {
    const Item item = stack[--sp];
    const Bvh8Node& q = nodes_[item.node];
    std::uint32_t below[kW] = {};
    for (std::uint32_t bits = item.rays; bits; bits &= bits - 1) {
      const auto j = static_cast<std::uint32_t>(std::countr_zero(bits));
      ATRACER_COUNT(stats, nodes_visited, 1);
      simd::vfloat<kW> tn;
      for (unsigned hits = slab[j]->test(q, t_cull[j], tn); hits; hits &= hits - 1) {
        const int c = std::countr_zero(hits);
        if (!(q.child[c] & Bvh8Node::kLeafBit)) {
          below[c] |= 1u << j;
          continue;
        }
        const std::uint32_t first = q.child[c] & ~Bvh8Node::kLeafBit;
        for (std::uint32_t k = first; k < first + q.packs[c]; ++k) {
          if (g.rays[k] == 0) {
            g.touched.push_back(k);
            g.nearest[k] = tn[c];
          }
          g.rays[k] |= 1u << j;
          g.nearest[k] = std::min(g.nearest[k], tn[c]);
          g.entry[k * kBatch + j] = tn[c];
        }
      }
    }
    for (int c = 0; c < kW; ++c)
      if (below[c]) stack[sp++] = {q.child[c], below[c]};
  }
}

void TwoLevel::gather(const Ray* rays, std::size_t n, std::uint32_t active, Gather& g, TraversalStats* stats) const {
  for (const std::uint32_t k : g.touched)  // what a call that threw left (each call clears its own)
    if (k < g.rays.size()) g.rays[k] = 0;
  g.touched.clear();
  if (nodes_.empty()) return;
  if (g.rays.size() != instances_.size()) {
    g.rays.assign(instances_.size(), 0);
    g.nearest.assign(instances_.size(), 0.0f);
    g.entry.assign(instances_.size() * kBatch, 0.0f);
  }
  // Rays that miss the whole top level's box before their nearest hit so far
  // (a still mesh's, say) skip its walk.
  for (std::uint32_t bits = active & (n >= 32 ? ~0u : (1u << n) - 1); bits; bits &= bits - 1) {
    const int j = std::countr_zero(bits);
    if (!may_enter(rays[j], box_, rays[j].tmax * kCullPad)) active &= ~(1u << j);
  }
  if (watertight_) collect<true>(rays, n, active, g, stats);
  else collect<false>(rays, n, active, g, stats);
  // The instances nearest first (ties: the lower slot), so that later ones meet shorter rays.
  std::sort(g.touched.begin(), g.touched.end(),
            [&](std::uint32_t a, std::uint32_t b) { return g.nearest[a] != g.nearest[b] ? g.nearest[a] < g.nearest[b] : a < b; });
}

template <class Skip>
std::size_t TwoLevel::take_rays(Gather& g, std::uint32_t slot, const Ray* rays, Ray* local, std::uint32_t* index, Skip&& skip) const {
  const Placed& p = instances_[slot];
  std::size_t m = 0;
  for (std::uint32_t bits = g.rays[slot]; bits; bits &= bits - 1) {
    const auto j = static_cast<std::uint32_t>(std::countr_zero(bits));
    if (skip(j)) continue;
    local[m] = to_object(p, rays[j]);
    index[m++] = j;
  }
  g.rays[slot] = 0;
  return m;
}

void TwoLevel::intersect_batch(std::span<Ray> rays, std::span<InstanceHit> hits, TraversalStats* stats) const {
  if (instances_.size() > kBatchInstances) {
    for (std::size_t i = 0; i < rays.size(); ++i) intersect(rays[i], hits[i], stats);
    return;
  }
  thread_local Gather g;
  for (std::size_t base = 0; base < rays.size(); base += kBatch) {
    const std::size_t n = std::min(kBatch, rays.size() - base);
    Ray* r = rays.data() + base;
    InstanceHit* h = hits.data() + base;
    Ray local[kBatch];
    Hit local_hits[kBatch];
    std::uint32_t index[kBatch];
    for (const Direct& d : direct_) {  // the still meshes first, with the world rays (a hit shortens its ray)
      std::fill(local_hits, local_hits + n, Hit{});
      meshes_[d.mesh].accel->intersect_batch(std::span<Ray>(r, n), std::span<Hit>(local_hits, n), stats);
      for (std::size_t j = 0; j < n; ++j)
        if (local_hits[j].valid()) h[j] = {local_hits[j], d.id};
    }
    gather(r, n, ~0u, g, stats);
    for (const std::uint32_t slot : g.touched) {
      const Placed& p = instances_[slot];
      // Not a ray the slot's box meets behind its nearest hit so far.
      const std::size_t m = take_rays(g, slot, r, local, index, [&](std::uint32_t j) { return g.entry[slot * kBatch + j] > r[j].tmax * kCullPad; });
      if (m == 0) continue;
      std::fill(local_hits, local_hits + m, Hit{});
      meshes_[p.mesh].accel->intersect_batch(std::span<Ray>(local, m), std::span<Hit>(local_hits, m), stats);
      for (std::size_t i = 0; i < m; ++i) {
        Ray& w = r[index[i]];
        if (local_hits[i].valid() && local_hits[i].t < w.tmax) {
          w.tmax = local_hits[i].t;
          h[index[i]] = {local_hits[i], ids_[slot]};
        }
      }
    }
  }
}

void TwoLevel::occluded_batch(std::span<const Ray> rays, std::span<std::uint8_t> occluded, TraversalStats* stats) const {
  if (instances_.size() > kBatchInstances) {
    for (std::size_t i = 0; i < rays.size(); ++i) occluded[i] = this->occluded(rays[i], stats) ? 1 : 0;
    return;
  }
  thread_local Gather g;
  for (std::size_t base = 0; base < rays.size(); base += kBatch) {
    const std::size_t n = std::min(kBatch, rays.size() - base);
    const Ray* r = rays.data() + base;
    std::uint8_t* o = occluded.data() + base;
    std::fill(o, o + n, std::uint8_t{0});
    Ray local[kBatch];
    std::uint8_t local_occ[kBatch];
    std::uint32_t index[kBatch];
    std::uint32_t open = ~0u;  // the rays not yet blocked
    for (const Direct& d : direct_) {
      meshes_[d.mesh].accel->occluded_batch(std::span<const Ray>(r, n), std::span<std::uint8_t>(local_occ, n), stats);
      for (std::size_t j = 0; j < n; ++j)
        if (local_occ[j]) { o[j] = 1; open &= ~(1u << j); }
    }
    gather(r, n, open, g, stats);
    for (const std::uint32_t slot : g.touched) {
      const Placed& p = instances_[slot];
      const std::size_t m = take_rays(g, slot, r, local, index, [&](std::uint32_t j) { return o[j] != 0; });  // not a blocked ray
      if (m == 0) continue;
      meshes_[p.mesh].accel->occluded_batch(std::span<const Ray>(local, m), std::span<std::uint8_t>(local_occ, m), stats);
      for (std::size_t i = 0; i < m; ++i)
        if (local_occ[i]) o[index[i]] = 1;
    }
  }
}

}  // namespace atracer
