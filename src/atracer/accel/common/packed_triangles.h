#pragma once
/// \file Leaf triangles stored for SIMD: packs of W triangles in SoA (the
/// pack test itself is pack_test.h). For Moeller-Trumbore a pack holds
/// vertex 0 and both edges (the test's own inputs); for the watertight test
/// the three corners exactly as the scene has them, so that a vertex shared
/// by two triangles is the same float in both (p0 + (p1 - p0) need not be
/// p1). The structure picks the layout with its mode (clear(corners)). Each
/// leaf owns whole packs; unused lanes hold NaN, which both tests reject.
#include <array>
#include <cstdint>
#include <iterator>
#include <limits>
#include <span>
#include <type_traits>
#include <vector>

#include "atracer/accel/common/pack_test.h"
#include "atracer/accel/common/slot_corners.h"
#include "atracer/core/triangle.h"
#include "atracer/scene/scene.h"
#include "atracer/simd/simd.h"
#include "atracer/util/aligned.h"
#include "atracer/util/blob.h"
#include "atracer/util/parallel.h"

namespace atracer {

/// The two steps of prefetching triangle `id` of a view for a gather: its
/// index triple, then (once that has arrived) its three vertices.
inline void prefetch_indices(const SceneView& view, std::uint32_t id) {
  __builtin_prefetch(&view.indices[3 * static_cast<std::size_t>(id)]);
}
inline void prefetch_vertices(const SceneView& view, std::uint32_t id) {
  for (std::size_t c = 0; c < 3; ++c) __builtin_prefetch(&view.positions[view.indices[3 * static_cast<std::size_t>(id) + c]]);
}
/// One of the two steps for triangles ids[0, n), skipping padding (kInvalidId).
inline void prefetch_triangles(const SceneView& view, const std::uint32_t* ids, std::size_t n, bool vertices) {
  for (std::size_t i = 0; i < n; ++i)
    if (ids[i] != kInvalidId) vertices ? prefetch_vertices(view, ids[i]) : prefetch_indices(view, ids[i]);
}

/// Whether PackedTriangles::fill_later() computes each pack's bounds.
enum class PackBounds : unsigned char { keep, skip };

/// What a lane holds for t: p0, e1, e2 (Moeller-Trumbore) or p0, p1, p2 (corners).
inline std::array<Vec3, 3> lane_values(const Triangle& t, bool corners) {
  return {t.p0, corners ? t.p1 : t.p1 - t.p0, corners ? t.p2 : t.p2 - t.p0};
}

/// Writes lane l of p: triangle t (id `id`) in the layout `corners` picks.
template <int W>
inline void set_lane(TriPack<W>& p, int l, const Triangle& t, std::uint32_t id, bool corners) {
  p.id[l] = id;
  const auto q = lane_values(t, corners);
  for (int k = 0; k < 3; ++k)
    for (int a = 0; a < 3; ++a) p.p[k][a][l] = q[k][a];
}
/// Writes lane l of p as padding: kInvalidId and NaN, which both tests reject.
template <int W>
inline void pad_lane(TriPack<W>& p, int l) {
  p.id[l] = kInvalidId;
  for (auto& corner : p.p)
    for (auto& axis : corner) axis[l] = std::numeric_limits<float>::quiet_NaN();
}

/// The leaves of LeafLayout::index: W ids per pack into `view`, each pack
/// gathered from the scene when a ray tests it, into the same lane values a
/// stored pack holds (so t, u and v are bit-identical to the copy layout's).
template <int W>
struct IndexedLeaves {
  static constexpr int kWidth = W;
  const std::uint32_t* ids;
  SceneView view;
  bool corners;
  TriPack<W> gather(std::uint32_t k) const {
    TriPack<W> p{};  // every lane is written below; the zeroing is three stores
    for (int l = 0; l < W; ++l) {
      const std::uint32_t id = ids[std::size_t{k} * W + static_cast<std::size_t>(l)];
      if (id == kInvalidId) pad_lane(p, l);
      else set_lane(p, l, view.triangle(id), id, corners);
    }
    return p;
  }
  template <class Lanes>
  bool intersect(std::uint32_t first, std::uint32_t n, const Lanes& lanes, Ray& ray, Hit& hit) const {
    return intersect_packs<W>([this](std::uint32_t k) { return gather(k); }, first, n, lanes, ray, hit);
  }
  template <class Lanes>
  bool occluded(std::uint32_t first, std::uint32_t n, const Lanes& lanes, const Ray& ray) const {
    return occluded_packs<W>([this](std::uint32_t k) { return gather(k); }, first, n, lanes, ray);
  }
};

/// The triangles of every leaf of a structure, in packs of W: copies
/// (LeafLayout::copy), or with `indexed` only their ids (LeafLayout::index:
/// traversals test leaves through indexed_leaves(), never intersect()).
template <int W>
class PackedTriangles {
 public:
  static constexpr int kWidth = W;

  /// Empties; `corners`: the watertight layout (corners), else Moeller-Trumbore's (edges);
  /// `indexed`: keep ids only (see IndexedLeaves).
  void clear(bool corners = false, bool indexed = false) {
    packs_.clear();
    ids_.clear();
    pack_bounds_.clear();
    later_.clear();
    slot_corners_.invalidate();
    corners_ = corners;
    indexed_ = indexed;
  }
  bool corners() const { return corners_; }
  bool indexed() const { return indexed_; }
  /// The leaves as ids into the view of the last build, refit or load (indexed() only).
  IndexedLeaves<W> indexed_leaves() const { return {ids_.data(), view_, corners_}; }
  void reserve(std::size_t triangles, std::size_t leaves) {
    if (indexed_) reserve_growing(ids_, (triangles / W + leaves + 1) * W);
    else reserve_growing(packs_, triangles / W + leaves + 1);
    reserve_growing(pack_bounds_, triangles / W + leaves + 1);
    reserve_growing(later_, leaves);
  }
  std::size_t pack_count() const { return indexed_ ? ids_.size() / W : packs_.size(); }
  static std::uint32_t packs_for(std::uint32_t triangles) { return (triangles + W - 1) / W; }
  /// The id in lane l of pack k (kInvalidId: padding), in either layout.
  std::uint32_t id(std::size_t k, int l) const { return indexed_ ? ids_[k * W + static_cast<std::size_t>(l)] : packs_[k].id[l]; }

  /// Appends a leaf of `count` triangles (ids into the view); returns its first
  /// pack and writes the conservative bounds of its triangles.
  std::uint32_t add_leaf(const SceneView& view, const std::uint32_t* ids, std::uint32_t count, BBox& bounds) {
    const std::uint32_t first = add_packs(count);
    pack_bounds_.resize(pack_count());
    if (indexed_) view_ = view;
    bounds = fill_leaf(first, view_source(view), ids, count);
    return first;
  }

  /// Appends a leaf's packs for triangles ids[0, count) without filling them
  /// (`ids` must stay valid until fill_later() does); returns its first pack.
  std::uint32_t add_leaf_later(const std::uint32_t* ids, std::uint32_t count) {
    const std::uint32_t first = add_packs(count);
    later_.push_back({first, count, ids});
    return first;
  }
  /// Fills the packs of every add_leaf_later() leaf, in parallel chunks of
  /// leaves on `threads` threads, prefetching the triangles of leaves ahead,
  /// and records their bounds as add_leaf() does. `gathered` (optional): the
  /// view's triangles in id order (make_prim_refs's copy), read instead of
  /// the view: one access per triangle whose address is known at once,
  /// instead of an index triple and then three vertices.
  /// PackBounds::skip: the pack bounds are not computed (as after load(),
  /// refit() computes them), for a build whose node boxes are already those
  /// bounds and that has no sweep to read them (sbvh, bvh8).
  void fill_later(const SceneView& view, unsigned threads, std::span<const Triangle> gathered = {},
                  PackBounds bounds = PackBounds::keep) {
    try {
      if (bounds == PackBounds::keep) fill_later<true>(view, threads, gathered);
      else fill_later<false>(view, threads, gathered);
    } catch (...) {
      pad_later();  // packs_ grows unzeroed: none may be left unwritten
      throw;
    }
  }
  template <bool Bounds>
  void fill_later(const SceneView& view, unsigned threads, std::span<const Triangle> gathered) {
    if constexpr (Bounds) pack_bounds_.resize(pack_count());
    else pack_bounds_.clear();
    if (indexed_) view_ = view;
    if (!gathered.empty()) {
      parallel_chunks(later_.size(), threads, [&](std::size_t begin, std::size_t end) {
        constexpr std::size_t kAhead = 4;  // leaves
        for (std::size_t j = begin; j < end; ++j) {
          if (j + kAhead < end) {
            const Later& a = later_[j + kAhead];
            for (std::uint32_t i = 0; i < a.count; ++i) {
              const char* t = reinterpret_cast<const char*>(&gathered[a.ids[i]]);
              __builtin_prefetch(t);
              __builtin_prefetch(t + sizeof(Triangle) - 1);
            }
          }
          (void)fill_leaf<Bounds>(later_[j].first, [&](std::uint32_t id) { return gathered[id]; }, later_[j].ids, later_[j].count);
        }
      }, 512);
      later_.clear();
      return;
    }
    parallel_chunks(later_.size(), threads, [&](std::size_t begin, std::size_t end) {
      constexpr std::size_t kIndexAhead = 4, kVertexAhead = 2;  // leaves
      for (std::size_t j = begin; j < end; ++j) {
        if (j + kIndexAhead < end) prefetch_triangles(view, later_[j + kIndexAhead].ids, later_[j + kIndexAhead].count, false);
        if (j + kVertexAhead < end) prefetch_triangles(view, later_[j + kVertexAhead].ids, later_[j + kVertexAhead].count, true);
        (void)fill_leaf<Bounds>(later_[j].first, view_source(view), later_[j].ids, later_[j].count);
      }
    }, 512);
    later_.clear();
  }

  /// Reloads every pack's triangles from new positions (same ids), in
  /// parallel chunks on `threads` threads, and keeps each pack's conservative
  /// bounds for leaf_bounds(); the index layout writes only the boxes. Walks
  /// the packs in order, each triangle's vertices found through SlotCorners
  /// and those of packs ahead prefetched, and writes each pack whole. (The
  /// id-order scatter this replaced touched three of a pack's cache lines and
  /// a lane box for every triangle: sbvh on the 100k exploding dragon took
  /// 2.1-2.4 ms, now 0.9, right after the frame's positions were evaluated.)
  /// Allocates only at the first refit after a build or load. Throws where a
  /// leaf holds a triangle the view does not have.
  void refit(const SceneView& view, unsigned threads) {
    pad_later();  // a build that threw before its fill_later(): its leaves as padding, not unwritten memory
    slot_corners_.update(view, pack_count() * W, [this](std::size_t s) { return id(s / W, static_cast<int>(s % W)); }, W);
    if (indexed_) view_ = view;  // only once the view is accepted: a refused one must not be traced
    pack_bounds_.resize(pack_count());
    if (indexed_) refit_packs<true>(view.positions.data(), threads);
    else refit_packs<false>(view.positions.data(), threads);
  }

  /// The conservative bounds of packs [first, first + n_packs) as the last
  /// add_leaf() or refit() found them.
  BBox leaf_bounds(std::uint32_t first, std::uint32_t n_packs) const {
    BBox b;
    for (std::uint32_t k = first; k < first + n_packs; ++k) b.extend(pack_bounds_[k]);
    return b;
  }

  /// Closest hit among the stored packs [first, first + n) in (ray.tmin,
  /// ray.tmax): shrinks ray.tmax. Lanes must match the layout (ShearedLanes
  /// with corners()). The copy layout only (indexed_leaves() otherwise).
  template <class Lanes>
  bool intersect(std::uint32_t first, std::uint32_t n, const Lanes& lanes, Ray& ray, Hit& hit) const {
    return intersect_packs<W>([this](std::uint32_t k) -> const TriPack<W>& { return packs_[k]; }, first, n, lanes, ray, hit);
  }
  template <class Lanes>
  bool occluded(std::uint32_t first, std::uint32_t n, const Lanes& lanes, const Ray& ray) const {
    return occluded_packs<W>([this](std::uint32_t k) -> const TriPack<W>& { return packs_[k]; }, first, n, lanes, ray);
  }

  std::size_t triangle_bytes() const { return indexed_ ? 0 : packs_.size() * W * 9 * sizeof(float); }
  std::size_t ref_bytes() const { return pack_count() * W * sizeof(std::uint32_t); }
  std::size_t padded_triangles() const { return pack_count() * W; }
  const TriPack<W>& pack(std::size_t i) const { return packs_[i]; }
  /// The stored packs (the copy layout; empty for indexed leaves).
  const UninitVector<TriPack<W>>& packs() const { return packs_; }

  /// Saved-structure form: the layout flag and each pack's triangle ids. The
  /// numbers themselves come from the scene again on load, so a file can
  /// never hold triangles the scene does not have.
  void save(BlobWriter& out) const {
    out.flag(corners_);
    std::vector<std::uint32_t> ids(pack_count() * W);
    for (std::size_t k = 0; k < pack_count(); ++k)
      for (int l = 0; l < W; ++l) ids[k * W + static_cast<std::size_t>(l)] = id(k, l);
    out.array(ids);
  }
  /// Reads what save() wrote and fills the packs from `view`, as a build
  /// does; the layout must be `corners`, every id a triangle of the view or
  /// padding, and the ids whole packs. `indexed`: keep the ids only (the
  /// layout is the loader's choice; the file is the same).
  void load(BlobReader& in, const SceneView& view, bool corners, bool indexed = false) {
    corners_ = in.flag("the triangle layout");
    if (corners_ != corners) throw in.corrupt("the triangle layout does not match the watertight flag");
    std::vector<std::uint32_t> ids;
    in.array(ids, "the triangle ids");
    if (ids.size() % W != 0) throw in.corrupt(std::to_string(ids.size()) + " triangle ids do not fill packs of " + std::to_string(W));
    const std::size_t triangles = view.triangle_count();
    for (std::uint32_t id : ids)
      if (id >= triangles && id != kInvalidId)
        throw in.corrupt("a pack holds triangle " + std::to_string(id) + " of " + std::to_string(triangles));
    pack_bounds_.clear();  // refit() computes them
    slot_corners_.invalidate();
    indexed_ = indexed;
    packs_.clear();
    ids_.clear();
    if (indexed_) {
      ids_.assign(ids.begin(), ids.end());
      view_ = view;
      return;
    }
    packs_.resize(ids.size() / W);
    for (std::size_t i = 0; i < ids.size(); ++i) fill_lane(packs_[i / W], static_cast<int>(i % W), view, ids[i]);
  }

 private:
  /// Writes every pack of the add_leaf_later() leaves not yet filled as
  /// padding and forgets them: after a build that threw between the two
  /// (packs_ grows unzeroed, so they would otherwise hold whatever the
  /// memory held), they then hold no triangle.
  void pad_later() noexcept {
    for (const Later& l : later_)
      for (std::uint32_t k = 0; k < packs_for(l.count); ++k)
        for (int lane = 0; lane < W; ++lane) {
          if (indexed_) ids_[(std::size_t{l.first} + k) * W + static_cast<std::size_t>(lane)] = kInvalidId;
          else pad_lane(packs_[l.first + k], lane);
        }
    later_.clear();
  }
  /// A triangle source for fill_leaf/fill_pack: the view itself.
  static auto view_source(const SceneView& view) {
    return [&view](std::uint32_t id) { return view.triangle(id); };
  }
  /// Room for a leaf of `count` triangles; returns its first pack.
  std::uint32_t add_packs(std::uint32_t count) {
    const auto first = static_cast<std::uint32_t>(pack_count());
    if (indexed_) ids_.resize(ids_.size() + std::size_t{packs_for(count)} * W);
    else packs_.resize(packs_.size() + packs_for(count));
    slot_corners_.invalidate();
    return first;
  }
  /// Fills the leaf's packs from `first` with triangles ids[0, count) (the
  /// last pack padded), records each pack's bounds and returns their union.
  /// Bounds false: the packs only (returns the empty box).
  template <bool Bounds = true, class Source>
  BBox fill_leaf(std::uint32_t first, const Source& source, const std::uint32_t* ids, std::uint32_t count) {
    BBox bounds;
    for (std::uint32_t k = 0; k < packs_for(count); ++k) {
      std::uint32_t lane_ids[W];
      for (std::uint32_t l = 0; l < W; ++l) lane_ids[l] = k * W + l < count ? ids[k * W + l] : kInvalidId;
      if (indexed_) {
        // Ids and the pack's box only.
        for (std::uint32_t l = 0; l < W; ++l) ids_[(std::size_t{first} + k) * W + l] = lane_ids[l];
        if constexpr (Bounds) {
          BBox b;
          for (std::uint32_t l = 0; l < W; ++l)
            if (lane_ids[l] != kInvalidId) b.extend(conservative_bounds(source(lane_ids[l])));
          pack_bounds_[first + k] = b;
        }
      } else {
        const BBox b = fill_pack<Bounds>(packs_[first + k], source, lane_ids);
        if constexpr (Bounds) pack_bounds_[first + k] = b;
      }
      if constexpr (Bounds) bounds.extend(pack_bounds_[first + k]);
    }
    return bounds;
  }
  /// Writes pack p from triangles ids[0, W) (kInvalidId: a padding lane);
  /// returns the union of their conservative bounds (Bounds false: the empty
  /// box). Gathers each triangle once.
  template <bool Bounds = true, class Source>
  BBox fill_pack(TriPack<W>& p, const Source& source, const std::uint32_t* ids) const {
    BBox b;
    for (int l = 0; l < W; ++l) {
      if (ids[l] == kInvalidId) {
        pad_lane(p, l);
        continue;
      }
      const Triangle t = source(ids[l]);
      if constexpr (Bounds) b.extend(conservative_bounds(t));
      set_lane(p, l, t, ids[l], corners_);
    }
    return b;
  }
  /// refit()'s walk over the packs (Indexed: boxes only). Each pack is one
  /// SIMD step: its W slots' corners (SlotCorners, laid out in groups of W)
  /// gathered axis by axis, the lane values and the conservative bounds
  /// computed lane-parallel with the same operations as lane_values() and
  /// conservative_bounds(), so every float is bit-identical to a build's.
  /// Against the lane-by-lane loop it replaced (`structures_bench --res 2
  /// --reps 21 --threads 1`, three alternating rounds, median refit ms):
  /// exploding-dragon bih 1.01 -> 0.83, sbvh 0.89 -> 0.73, bvh8 0.86 -> 0.59,
  /// sbih2 0.95 -> 0.76; kitchen bih 1.01 -> 0.77, bvh8 0.89 -> 0.61.
  template <bool Indexed>
  void refit_packs(const Vec3* pos, unsigned threads) {
    static_assert(sizeof(Vec3) == 3 * sizeof(float), "positions are packed floats");
    TriPack<W>* packs = packs_.data();
    const std::uint32_t* all_ids = ids_.data();
    const std::uint32_t* corners = slot_corners_.data();
    BBox* boxes = pack_bounds_.data();
    const bool corner_layout = corners_;
    // The gathers index floats with int32: 3 * vertex must fit.
    ATRACER_CHECK(slot_corners_.vertices_used() <= static_cast<std::size_t>(INT32_MAX / 3),
                  "too many vertices for a refit's gathers");
    parallel_chunks(pack_count(), threads, [=](std::size_t begin, std::size_t end) {
      constexpr std::size_t kAhead = 16;  // packs
      for (std::size_t k = begin; k < end; ++k) {
        if (k + kAhead < end)
          for (std::size_t i = 0; i < W * 3; ++i) __builtin_prefetch(pos + corners[(k + kAhead) * W * 3 + i]);
        const std::uint32_t* ids = Indexed ? all_ids + k * W : packs[k].id;
        boxes[k] = refit_pack<Indexed>(reinterpret_cast<const float*>(pos), corners + k * W * 3, ids,
                                       Indexed ? nullptr : &packs[k], corner_layout);
      }
    }, 1024);
  }
  /// One pack of refit_packs(): `c` its 3 W corners (first corners, second,
  /// third), `ids` its W ids; writes the lane values into `p` (unless
  /// Indexed; padding lanes get pad_lane()'s NaNs) and returns the conservative
  /// bounds of its triangles.
  template <bool Indexed>
  static BBox refit_pack(const float* pos, const std::uint32_t* c, const std::uint32_t* ids, TriPack<W>* p,
                         bool corner_layout) {
    using F = simd::vfloat<W>;
    using I = simd::vint<W>;
    const typename I::native id_lanes = I::load(reinterpret_cast<const std::int32_t*>(ids)).v;
    const simd::vmask<W> live(id_lanes != static_cast<std::int32_t>(kInvalidId));
    F v[3][3];  // v[corner][axis]
    for (int k = 0; k < 3; ++k) simd::gather_xyz(pos, reinterpret_cast<const std::int32_t*>(c + k * W), v[k]);
    BBox b;
    for (int a = 0; a < 3; ++a) {
      // conservative_bounds(), lane by lane.
      const F lo = simd::min(simd::min(v[0][a], v[1][a]), v[2][a]);
      const F hi = simd::max(simd::max(v[0][a], v[1][a]), v[2][a]);
      const F pad = F::broadcast(kBoundsPadRelative) * simd::max(simd::abs(lo), simd::abs(hi)) +
                    F::broadcast(kBoundsPadAbsolute);
      b.lo[a] = simd::reduce_min(simd::select(live, lo - pad, F::broadcast(kInfinity)));
      b.hi[a] = simd::reduce_max(simd::select(live, hi + pad, F::broadcast(-kInfinity)));
    }
    if constexpr (!Indexed) {
      const F pad = F::broadcast(std::numeric_limits<float>::quiet_NaN());  // pad_lane()'s, without reading the pack
      for (int a = 0; a < 3; ++a) {
        const F e1 = corner_layout ? v[1][a] : v[1][a] - v[0][a];
        const F e2 = corner_layout ? v[2][a] : v[2][a] - v[0][a];
        simd::select(live, v[0][a], pad).store(p->p[0][a]);
        simd::select(live, e1, pad).store(p->p[1][a]);
        simd::select(live, e2, pad).store(p->p[2][a]);
      }
    }
    return b;
  }
  /// Writes lane l of p from triangle `id` (NaN for padding).
  void fill_lane(TriPack<W>& p, int l, const SceneView& view, std::uint32_t id) const {
    if (id == kInvalidId) pad_lane(p, l);
    else set_lane(p, l, view.triangle(id), id, corners_);
  }
  /// Unzeroed on growing (UninitVector): every pack is written whole, each
  /// lane by set_lane or pad_lane, by the add_leaf, fill_later or load that
  /// made room for it, before any traversal or save reads it.
  UninitVector<TriPack<W>> packs_;
  static_assert(std::is_trivially_default_constructible_v<TriPack<W>>, "a resize of packs_ must write nothing");
  AlignedVector<std::uint32_t> ids_;  ///< LeafLayout::index: W ids per pack (padding kInvalidId); packs_ stays empty.
  SceneView view_;                    ///< LeafLayout::index: what the ids index (last build, refit or load).
  AlignedVector<BBox> pack_bounds_;  ///< Per pack, from add_leaf() or the last refit() (working memory, not counted).
  struct Later {
    std::uint32_t first, count;
    const std::uint32_t* ids;
  };
  AlignedVector<Later> later_;  ///< Leaves add_leaf_later() appended and fill_later() has not filled.
  SlotCorners slot_corners_;  ///< refit()'s cache of each slot's vertex indices, working memory too.
  bool corners_ = false;
  bool indexed_ = false;
};

}  // namespace atracer
