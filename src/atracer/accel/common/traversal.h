#pragma once
/// \file Pieces every structure's build and traversal share.
#include <algorithm>
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/accel/common/packed_triangles.h"
#include "atracer/core/prim_ref.h"
#include "atracer/util/parallel.h"

namespace atracer {

/// Runs fn(begin, end) over [0, n) in chunks of 16384 on `threads` threads
/// (one chunk per task, so the work does not depend on the thread count).
template <class Fn>
inline void parallel_chunks(std::size_t n, unsigned threads, Fn&& fn) {
  constexpr std::size_t kChunk = 16384;
  parallel_for((n + kChunk - 1) / kChunk, n > kChunk ? threads : 1, [&](std::size_t c, unsigned) {
    fn(c * kChunk, std::min(n, (c + 1) * kChunk));
  });
}

/// Conservative bounds and centroid of every triangle: the builders' input.
inline std::vector<PrimRef> make_prim_refs(const SceneView& scene, unsigned threads = 1) {
  std::vector<PrimRef> refs(scene.triangle_count());
  parallel_chunks(refs.size(), threads, [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      const Triangle t = scene.triangle(i);
      refs[i] = {conservative_bounds(t), t.centroid()};
    }
  });
  return refs;
}

/// A ray's box-test data; in watertight mode every plane is moved out by
/// watertight_box_pad() of the structure's root box.
template <bool Watertight>
inline RayPrecomp box_ray(const Ray& ray, const BBox& root) {
  RayPrecomp rp(ray);
  if constexpr (Watertight) rp.widen(watertight_box_pad(root, ray.org));
  return rp;
}

/// Tests a leaf's packs. Any hit: returns true on the first hit. Closest hit:
/// records a closer hit, sets `found` and tightens `t_cull`; returns false.
template <bool AnyHit, int W, class Lanes>
inline bool test_leaf(const PackedTriangles<W>& tris, std::uint32_t first, std::uint32_t packs,
                      const Lanes& lanes, Ray& ray, Hit* hit, bool& found, float& t_cull,
                      TraversalStats* stats) {
  ATRACER_COUNT(stats, tris_tested, packs * W);
  if constexpr (AnyHit) {
    return tris.occluded(first, packs, lanes, ray);
  } else {
    if (tris.intersect(first, packs, lanes, ray, *hit)) {
      found = true;
      t_cull = ray.tmax * kCullPad;
    }
    return false;
  }
}

/// Accel whose closest- and any-hit queries, in either triangle-test mode, are
/// one traversal templated on AnyHit and Watertight: Derived provides
/// `template <bool AnyHit, bool Watertight> bool traverse(Ray&, Hit*, TraversalStats*) const`.
/// The mode is picked once per query, so each is its own compiled loop.
template <class Derived>
class TraversalAccel : public Accel {
 public:
  bool intersect(Ray& ray, Hit& hit, TraversalStats* stats) const override {
    const Derived* d = static_cast<const Derived*>(this);
    return watertight_ ? d->template traverse<false, true>(ray, &hit, stats) : d->template traverse<false, false>(ray, &hit, stats);
  }
  bool occluded(const Ray& ray, TraversalStats* stats) const override {
    Ray r = ray;
    const Derived* d = static_cast<const Derived*>(this);
    return watertight_ ? d->template traverse<true, true>(r, nullptr, stats) : d->template traverse<true, false>(r, nullptr, stats);
  }
};

}  // namespace atracer
