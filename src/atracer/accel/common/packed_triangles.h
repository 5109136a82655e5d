#pragma once
/// \file Leaf triangles stored for SIMD: packs of W triangles in SoA (vertex 0
/// and both edges), tested W at a time with Moeller-Trumbore. Each leaf owns
/// whole packs; unused lanes hold a zero triangle, which the test rejects
/// (det = 0). The arithmetic repeats intersect_triangle() operation for
/// operation, so a lane's t is bit-identical to the scalar test's.
#include <cstdint>
#include <vector>

#include "atracer/core/triangle.h"
#include "atracer/scene/scene.h"
#include "atracer/simd/simd.h"
#include "atracer/util/aligned.h"

namespace atracer {

template <int W>
struct alignas(64) TriPack {
  float p0[3][W];
  float e1[3][W];
  float e2[3][W];
  std::uint32_t id[W];
};

/// A ray broadcast to W lanes.
template <int W>
struct RayLanes {
  simd::vfloat<W> o[3], d[3];
  explicit RayLanes(const Ray& r) {
    for (int a = 0; a < 3; ++a) {
      o[a] = simd::vfloat<W>::broadcast(r.org[a]);
      d[a] = simd::vfloat<W>::broadcast(r.dir[a]);
    }
  }
};

/// Lanes of `p` hit in (tmin, tmax); writes t, u, v for every lane.
template <int W>
inline simd::vmask<W> intersect_pack(const TriPack<W>& p, const RayLanes<W>& r, simd::vfloat<W> tmin,
                                     simd::vfloat<W> tmax, simd::vfloat<W>& t, simd::vfloat<W>& u,
                                     simd::vfloat<W>& v) {
  using F = simd::vfloat<W>;
  const F e1x = F::load(p.e1[0]), e1y = F::load(p.e1[1]), e1z = F::load(p.e1[2]);
  const F e2x = F::load(p.e2[0]), e2y = F::load(p.e2[1]), e2z = F::load(p.e2[2]);
  const F pvx = r.d[1] * e2z - r.d[2] * e2y;
  const F pvy = r.d[2] * e2x - r.d[0] * e2z;
  const F pvz = r.d[0] * e2y - r.d[1] * e2x;
  const F det = e1x * pvx + e1y * pvy + e1z * pvz;
  const F scale = simd::abs(e1x * pvx) + simd::abs(e1y * pvy) + simd::abs(e1z * pvz);
  simd::vmask<W> ok = simd::abs(det) > F::broadcast(kDetRelativeEpsilon) * scale;
  const F inv_det = F::broadcast(1.0f) / det;
  const F tvx = r.o[0] - F::load(p.p0[0]), tvy = r.o[1] - F::load(p.p0[1]), tvz = r.o[2] - F::load(p.p0[2]);
  u = (tvx * pvx + tvy * pvy + tvz * pvz) * inv_det;
  ok = ok & (u >= F::broadcast(0.0f)) & (u <= F::broadcast(1.0f));
  const F qvx = tvy * e1z - tvz * e1y;
  const F qvy = tvz * e1x - tvx * e1z;
  const F qvz = tvx * e1y - tvy * e1x;
  v = (r.d[0] * qvx + r.d[1] * qvy + r.d[2] * qvz) * inv_det;
  ok = ok & (v >= F::broadcast(0.0f)) & (u + v <= F::broadcast(1.0f));
  t = (e2x * qvx + e2y * qvy + e2z * qvz) * inv_det;
  return ok & (t > tmin) & (t < tmax);
}

/// The triangles of every leaf of a structure, in packs of W.
template <int W>
class PackedTriangles {
 public:
  static constexpr int kWidth = W;

  void clear() { packs_.clear(); }
  void reserve(std::size_t triangles, std::size_t leaves) { packs_.reserve(triangles / W + leaves + 1); }
  std::size_t pack_count() const { return packs_.size(); }
  static std::uint32_t packs_for(std::uint32_t triangles) { return (triangles + W - 1) / W; }

  /// Appends a leaf of `count` triangles (ids into the view); returns its first
  /// pack and writes the conservative bounds of its triangles.
  std::uint32_t add_leaf(const SceneView& view, const std::uint32_t* ids, std::uint32_t count, BBox& bounds) {
    const auto first = static_cast<std::uint32_t>(packs_.size());
    packs_.resize(packs_.size() + packs_for(count));
    bounds = BBox{};
    for (std::uint32_t i = 0; i < packs_for(count) * W; ++i)
      bounds.extend(set_lane(first, i, view, i < count ? ids[i] : kInvalidId));
    return first;
  }

  /// Reloads a leaf's triangles from new positions (same ids); returns their bounds.
  BBox refit_leaf(const SceneView& view, std::uint32_t first, std::uint32_t n_packs) {
    BBox bounds;
    for (std::uint32_t i = 0; i < n_packs * W; ++i) bounds.extend(set_lane(first, i, view, packs_[first + i / W].id[i % W]));
    return bounds;
  }

  /// Closest hit among packs [first, first + n) in (ray.tmin, ray.tmax): shrinks ray.tmax.
  bool intersect(std::uint32_t first, std::uint32_t n, const RayLanes<W>& lanes, Ray& ray, Hit& hit) const {
    using F = simd::vfloat<W>;
    bool found = false;
    const F tmin = F::broadcast(ray.tmin);
    for (std::uint32_t k = first; k < first + n; ++k) {
      F t, u, v;
      const unsigned bits = intersect_pack(packs_[k], lanes, tmin, F::broadcast(ray.tmax), t, u, v).bits();
      if (!bits) continue;
      int best = -1;
      for (unsigned b = bits; b; b &= b - 1) {
        const int lane = simd::first_bit(b);
        if (best < 0 || t[lane] < t[best]) best = lane;
      }
      ray.tmax = t[best];
      hit = {t[best], packs_[k].id[best], u[best], v[best]};
      found = true;
    }
    return found;
  }

  bool occluded(std::uint32_t first, std::uint32_t n, const RayLanes<W>& lanes, const Ray& ray) const {
    using F = simd::vfloat<W>;
    const F tmin = F::broadcast(ray.tmin), tmax = F::broadcast(ray.tmax);
    for (std::uint32_t k = first; k < first + n; ++k) {
      F t, u, v;
      if (intersect_pack(packs_[k], lanes, tmin, tmax, t, u, v).any()) return true;
    }
    return false;
  }

  std::size_t triangle_bytes() const { return packs_.size() * W * 9 * sizeof(float); }
  std::size_t ref_bytes() const { return packs_.size() * W * sizeof(std::uint32_t); }
  std::size_t padded_triangles() const { return packs_.size() * W; }
  const TriPack<W>& pack(std::size_t i) const { return packs_[i]; }

 private:
  /// Writes lane i (counted from pack `first`) from triangle `id`; returns its bounds (empty for padding).
  BBox set_lane(std::uint32_t first, std::uint32_t i, const SceneView& view, std::uint32_t id) {
    TriPack<W>& p = packs_[first + i / W];
    const int l = static_cast<int>(i % W);
    p.id[l] = id;
    if (id == kInvalidId) {
      for (int a = 0; a < 3; ++a) p.p0[a][l] = p.e1[a][l] = p.e2[a][l] = 0.0f;
      return BBox{};
    }
    const Triangle t = view.triangle(id);
    const Vec3 e1 = t.p1 - t.p0, e2 = t.p2 - t.p0;
    for (int a = 0; a < 3; ++a) {
      p.p0[a][l] = t.p0[a];
      p.e1[a][l] = e1[a];
      p.e2[a][l] = e2[a];
    }
    return conservative_bounds(t);
  }

  AlignedVector<TriPack<W>> packs_;
};

}  // namespace atracer
