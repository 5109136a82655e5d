#pragma once
/// \file Pieces every structure's build and traversal share.
#include <algorithm>
#include <cstddef>
#include <span>
#include <type_traits>
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/accel/bvh/binned_sah.h"
#include "atracer/accel/common/packed_triangles.h"
#include "atracer/core/prim_ref.h"
#include "atracer/util/aligned.h"
#include "atracer/util/parallel.h"

namespace atracer {

/// Conservative bounds and their centre for every triangle (the builders'
/// input: binning sorts by the box's centre, as Embree's builders do, not by
/// the triangle's vertex mean; on long thin triangles the two differ, and the
/// box centre gave the SAH builders fewer nodes and triangles per ray: sbvh
/// primary rays on sponza 2.79 -> 3.40 Mrays/s, sbih2 1.21 -> 1.87),
/// written into `refs` (resized; its memory is reused); and, when `triangles`
/// is given, each triangle itself in id order (the gather a pack fill would
/// otherwise repeat at random: PackedTriangles::fill_later); and, when
/// `areas` is given, each triangle's area in id order (for
/// SlotOrder::most_cover_last, which is not the builders' business).
inline void make_prim_refs(const SceneView& scene, unsigned threads, std::vector<PrimRef>& refs,
                           AlignedVector<Triangle>* triangles = nullptr, AlignedVector<float>* areas = nullptr) {
  // Fresh arrays fault in by 2 MiB (reserve_huge); on later builds they are already there.
  reserve_huge(refs, scene.triangle_count());
  refs.resize(scene.triangle_count());
  if (triangles) {
    reserve_huge(*triangles, scene.triangle_count());
    triangles->resize(scene.triangle_count());
  }
  if (areas) {
    reserve_huge(*areas, scene.triangle_count());
    areas->resize(scene.triangle_count());
  }
  parallel_chunks(refs.size(), threads, [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      const Triangle t = scene.triangle(i);
      const BBox b = conservative_bounds(t);
      refs[i] = {b, b.center()};
      if (triangles) (*triangles)[i] = t;
      if (areas) (*areas)[i] = 0.5f * length(t.normal());
    }
  });
}
inline std::vector<PrimRef> make_prim_refs(const SceneView& scene, unsigned threads = 1) {
  std::vector<PrimRef> refs;
  make_prim_refs(scene, threads, refs);
  return refs;
}

/// Memory one build leaves to the next. A structure that is rebuilt every
/// frame keeps one, so that each build writes to pages the last one already
/// touched instead of page-faulting fresh ones (a third of a 100k-triangle
/// binned-SAH build's time when the arrays came from the allocator anew).
/// It is working memory only: Accel::memory() does not count it.
struct BuildScratch {
  std::vector<PrimRef> prims;              ///< make_prim_refs's output.
  AlignedVector<Triangle> triangles;       ///< Its triangles in id order, for fill_later (see copy_for).
  bool copied = false;                     ///< Whether the last build filled `triangles`.
  AlignedVector<float> areas;              ///< Triangle areas in id order, where the structure asks for them.
  /// Where make_prim_refs should copy the triangles, or null where the copy
  /// does not pay. It pays for a triangle soup (more vertices than triangles:
  /// the exploding dragon's 300,000 for 100,000): there a pack fill gathers
  /// scattered corners, 5.7 ms of its 27.8 ms sbvh build. With shared
  /// vertices (kitchen: 63,706 for 110,561) the vertex array stays in cache
  /// and the copy only costs.
  AlignedVector<Triangle>* copy_for(const SceneView& view) {
    copied = view.positions.size() > view.triangle_count();
    return copied ? &triangles : nullptr;
  }
  std::span<const Triangle> copy() const { return copied ? std::span<const Triangle>(triangles) : std::span<const Triangle>(); }
  ScratchBytes refs, tmp;                  ///< The builders' own reference arrays (not zeroed: they write them first).
  /// `buf` as room for n objects of trivial type T (grown, never shrunk), uninitialised.
  template <class T>
  static T* room(ScratchBytes& buf, std::size_t n) {
    static_assert(std::is_trivially_copyable_v<T> && alignof(T) <= 64, "scratch holds plain data");
    return reinterpret_cast<T*>(buf.room(n * sizeof(T)));
  }
};

/// make_prim_refs for the binned-SAH builders: each triangle's conservative
/// bounds written as the builder's own reference (build_refs), with the
/// triangles and areas as make_prim_refs writes them; then
/// build_binned_sah(triangle_count, config, tree, scratch).
inline void make_build_refs(const SceneView& scene, unsigned threads, BuildScratch& scratch,
                            AlignedVector<Triangle>* triangles = nullptr, AlignedVector<float>* areas = nullptr) {
  const std::size_t n = scene.triangle_count();
  ATRACER_CHECK(n < 0x7f800000u, "too many primitives for 32-bit references");
  BuildRef* const refs = build_refs(scratch, n);
  if (triangles) {
    reserve_huge(*triangles, n);
    triangles->resize(n);
  }
  if (areas) {
    reserve_huge(*areas, n);
    areas->resize(n);
  }
  parallel_chunks(n, threads, [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      const Triangle t = scene.triangle(i);
      refs[i].set(conservative_bounds(t), static_cast<std::uint32_t>(i));
      if (triangles) (*triangles)[i] = t;
      if (areas) (*areas)[i] = 0.5f * length(t.normal());
    }
  });
}

/// The split BVH's input (build_spatial_sah clips the triangles themselves):
/// every triangle in id order in scratch.triangles, which the pack fill then
/// reads too (scratch.copied), and each one's area where `areas` is given.
inline void copy_triangles(const SceneView& scene, unsigned threads, BuildScratch& scratch, AlignedVector<float>* areas = nullptr) {
  const std::size_t n = scene.triangle_count();
  ATRACER_CHECK(n < 0x7f800000u, "too many primitives for 32-bit references");
  reserve_huge(scratch.triangles, n);
  scratch.triangles.resize(n);
  scratch.copied = true;
  if (areas) {
    reserve_huge(*areas, n);
    areas->resize(n);
  }
  parallel_chunks(n, threads, [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      scratch.triangles[i] = scene.triangle(i);
      if (areas) (*areas)[i] = 0.5f * length(scratch.triangles[i].normal());
    }
  });
}

/// A tree's SAH cost (Accel::sah_cost()), summed from its node boxes as a
/// build or refit sweep meets them.
struct SahSum {
  float k_traversal, k_intersect;
  double sum = 0;
  void inner(const BBox& b) { sum += static_cast<double>(k_traversal) * static_cast<double>(b.half_area()); }
  void leaf(const BBox& b, std::uint32_t triangles) {
    sum += static_cast<double>(k_intersect) * triangles * static_cast<double>(b.half_area());
  }
  double cost(const BBox& root) const { return sum / std::max(static_cast<double>(root.half_area()), 1e-30); }
};

/// A ray's box-test data; in watertight mode every plane is moved out by
/// watertight_box_pad() of the structure's root box.
template <bool Watertight>
inline RayPrecomp box_ray(const Ray& ray, const BBox& root) {
  RayPrecomp rp(ray);
  if constexpr (Watertight) rp.widen(watertight_box_pad(root, ray.org));
  return rp;
}

/// The ray a traversal takes: any hit only reads it (so occluded() passes the
/// caller's own), closest hit shortens its tmax.
template <bool AnyHit>
using TraceRay = std::conditional_t<AnyHit, const Ray, Ray>;

/// Tests a leaf's packs (of PackedTriangles, stored, or IndexedLeaves,
/// gathered). Any hit: returns true on the first hit. Closest hit: records a
/// closer hit, sets `found` and tightens `t_cull`; returns false.
template <bool AnyHit, class Tris, class Lanes>
inline bool test_leaf(const Tris& tris, std::uint32_t first, std::uint32_t packs,
                      const Lanes& lanes, TraceRay<AnyHit>& ray, Hit* hit, bool& found, float& t_cull,
                      TraversalStats* stats) {
  constexpr int W = Tris::kWidth;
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
/// `template <bool AnyHit, bool Watertight> bool traverse(TraceRay<AnyHit>&, Hit*, TraversalStats*) const`.
/// The mode is picked once per query, so each is its own compiled loop.
template <class Derived>
class TraversalAccel : public Accel {
 public:
  bool intersect(Ray& ray, Hit& hit, TraversalStats* stats) const override {
    const Derived* d = static_cast<const Derived*>(this);
    return watertight_ ? d->template traverse<false, true>(ray, &hit, stats) : d->template traverse<false, false>(ray, &hit, stats);
  }
  /// The caller's ray itself, not a copy: a caller has usually just stored
  /// it field by field, and one 32-byte load of those stores cannot be
  /// forwarded from them (the copy's stall was 3% of a kitchen AO frame in
  /// `perf`, and the frame ran 1.08x faster without it).
  bool occluded(const Ray& ray, TraversalStats* stats) const override {
    const Derived* d = static_cast<const Derived*>(this);
    return watertight_ ? d->template traverse<true, true>(ray, nullptr, stats) : d->template traverse<true, false>(ray, nullptr, stats);
  }
};

}  // namespace atracer

/// Explicit instances of a TraversalAccel's four traversals, for its .cpp: the
/// inline queries above may be called from elsewhere (tests hold the class itself).
#define ATRACER_TRAVERSAL_INSTANCES(Class)                                                           \
  template bool Class::traverse<false, false>(Ray&, Hit*, TraversalStats*) const;                    \
  template bool Class::traverse<false, true>(Ray&, Hit*, TraversalStats*) const;                     \
  template bool Class::traverse<true, false>(const Ray&, Hit*, TraversalStats*) const;               \
  template bool Class::traverse<true, true>(const Ray&, Hit*, TraversalStats*) const
