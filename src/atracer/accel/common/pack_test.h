#pragma once
/// \file The pack intersector: W triangles of a TriPack tested at once with
/// Moeller-Trumbore (the edge layout: p0, e1, e2) or the watertight test (the
/// corner layout: p0, p1, p2), and the closest- and any-hit loops over a
/// leaf's packs that every structure's leaf test calls. The storage of the
/// packs is packed_triangles.h. The arithmetic repeats intersect_triangle()
/// and intersect_triangle_watertight() operation for operation, so a lane's
/// t is bit-identical to the scalar tests'.
#include <cstdint>
#include <limits>
#include <type_traits>

#include "atracer/core/ray.h"
#include "atracer/core/triangle.h"
#include "atracer/simd/simd.h"

namespace atracer {

/// Aligned to one W-lane vector, so every row is one aligned load: 160
/// bytes for W = 4, where 64-byte alignment padded each pack to 192 (a
/// sixth of sbvh's, bih's and the kd-tree's triangle memory, and of what
/// their refit writes); 320 and 640 bytes for W = 8 and 16 either way.
template <int W>
struct alignas(W * sizeof(float)) TriPack {
  float p[3][3][W];  ///< p[k][axis][lane]: p0, e1, e2 (Moeller-Trumbore) or p0, p1, p2 (watertight)
  std::uint32_t id[W];
};
static_assert(sizeof(TriPack<4>) == 160 && sizeof(TriPack<8>) == 320 && sizeof(TriPack<16>) == 640, "no padding");

/// A ray broadcast to W lanes: what the Moeller-Trumbore pack test reads.
template <int W>
struct RayLanes {
  static constexpr bool kWatertight = false;
  simd::vfloat<W> o[3], d[3];
  explicit RayLanes(const Ray& r) {
    for (int a = 0; a < 3; ++a) {
      o[a] = simd::vfloat<W>::broadcast(r.org[a]);
      d[a] = simd::vfloat<W>::broadcast(r.dir[a]);
    }
  }
};

/// A ray broadcast to W lanes with the watertight test's shear. The leaf test
/// is chosen by the lanes' type (overloads of pack_hits), so each mode is its
/// own compiled traversal with no per-pack branch.
template <int W>
struct ShearedLanes {
  static constexpr bool kWatertight = true;
  RayLanes<W> ray;
  ShearedRay sheared;
  simd::vfloat<W> sx, sy, sz;
  explicit ShearedLanes(const Ray& r)
      : ray(r), sheared(r), sx(simd::vfloat<W>::broadcast(sheared.sx)), sy(simd::vfloat<W>::broadcast(sheared.sy)),
        sz(simd::vfloat<W>::broadcast(sheared.sz)) {}
};

/// The lanes of one mode: ShearedLanes for the watertight test, else RayLanes.
template <int W, bool Watertight>
using LanesFor = std::conditional_t<Watertight, ShearedLanes<W>, RayLanes<W>>;

/// Lanes of `p` (edge layout) hit in (tmin, tmax); writes t, u, v for every lane.
template <int W>
inline simd::vmask<W> intersect_pack(const TriPack<W>& p, const RayLanes<W>& r, simd::vfloat<W> tmin,
                                     simd::vfloat<W> tmax, simd::vfloat<W>& t, simd::vfloat<W>& u,
                                     simd::vfloat<W>& v) {
  using F = simd::vfloat<W>;
  const F p0x = F::load(p.p[0][0]), p0y = F::load(p.p[0][1]), p0z = F::load(p.p[0][2]);
  const F e1x = F::load(p.p[1][0]), e1y = F::load(p.p[1][1]), e1z = F::load(p.p[1][2]);
  const F e2x = F::load(p.p[2][0]), e2y = F::load(p.p[2][1]), e2z = F::load(p.p[2][2]);
  const F pvx = r.d[1] * e2z - r.d[2] * e2y;
  const F pvy = r.d[2] * e2x - r.d[0] * e2z;
  const F pvz = r.d[0] * e2y - r.d[1] * e2x;
  const F det = e1x * pvx + e1y * pvy + e1z * pvz;
  const F scale = simd::abs(e1x * pvx) + simd::abs(e1y * pvy) + simd::abs(e1z * pvz);
  simd::vmask<W> ok = simd::abs(det) > F::broadcast(kDetRelativeEpsilon) * scale;
  const F inv_det = F::broadcast(1.0f) / det;
  const F tvx = r.o[0] - p0x, tvy = r.o[1] - p0y, tvz = r.o[2] - p0z;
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

/// The watertight test on the lanes of `p` (corner layout; intersect_triangle_watertight()
/// operation for operation): lanes hit in (tmin, tmax); writes t, u, v.
template <int W>
inline simd::vmask<W> intersect_pack_watertight(const TriPack<W>& p, const ShearedLanes<W>& r, simd::vfloat<W> tmin,
                                                simd::vfloat<W> tmax, simd::vfloat<W>& t, simd::vfloat<W>& u,
                                                simd::vfloat<W>& v) {
  using F = simd::vfloat<W>;
  const int kx = r.sheared.kx, ky = r.sheared.ky, kz = r.sheared.kz;
  const F ox = r.ray.o[kx], oy = r.ray.o[ky], oz = r.ray.o[kz];
  const F az = F::load(p.p[0][kz]) - oz, bz = F::load(p.p[1][kz]) - oz, cz = F::load(p.p[2][kz]) - oz;
  const F ax = (F::load(p.p[0][kx]) - ox) - r.sx * az, ay = (F::load(p.p[0][ky]) - oy) - r.sy * az;
  const F bx = (F::load(p.p[1][kx]) - ox) - r.sx * bz, by = (F::load(p.p[1][ky]) - oy) - r.sy * bz;
  const F cx = (F::load(p.p[2][kx]) - ox) - r.sx * cz, cy = (F::load(p.p[2][ky]) - oy) - r.sy * cz;
  F e0 = cx * by - cy * bx, e1 = ax * cy - ay * cx, e2 = bx * ay - by * ax;
  const F zero = F::broadcast(0.0f);
  if (const unsigned exact = ((e0 == zero) | (e1 == zero) | (e2 == zero)).bits()) {
    // Rare: an edge function is exactly 0 in float; redo those lanes in double.
    alignas(64) float l0[W], l1[W], l2[W];
    for (int i = 0; i < W; ++i) { l0[i] = e0[i]; l1[i] = e1[i]; l2[i] = e2[i]; }
    for (unsigned b = exact; b; b &= b - 1) {
      const int i = simd::first_bit(b);
      watertight_edges(ax[i], ay[i], bx[i], by[i], cx[i], cy[i], l0[i], l1[i], l2[i]);
    }
    e0 = F::load(l0); e1 = F::load(l1); e2 = F::load(l2);
  }
  const simd::vmask<W> any_neg = (e0 < zero) | (e1 < zero) | (e2 < zero);
  const simd::vmask<W> any_pos = (e0 > zero) | (e1 > zero) | (e2 > zero);
  const F det = e0 + e1 + e2;
  const F inv_det = F::broadcast(1.0f) / det;
  t = (e0 * (r.sz * az) + e1 * (r.sz * bz) + e2 * (r.sz * cz)) * inv_det;
  u = e1 * inv_det;
  v = e2 * inv_det;
  return ~(any_neg & any_pos) & ~(det == zero) & (t > tmin) & (t < tmax);
}

/// The test the lanes' type asks for.
template <int W>
inline simd::vmask<W> pack_hits(const TriPack<W>& p, const RayLanes<W>& r, simd::vfloat<W> tmin, simd::vfloat<W> tmax,
                                simd::vfloat<W>& t, simd::vfloat<W>& u, simd::vfloat<W>& v) {
  return intersect_pack(p, r, tmin, tmax, t, u, v);
}
template <int W>
inline simd::vmask<W> pack_hits(const TriPack<W>& p, const ShearedLanes<W>& r, simd::vfloat<W> tmin, simd::vfloat<W> tmax,
                                simd::vfloat<W>& t, simd::vfloat<W>& u, simd::vfloat<W>& v) {
  return intersect_pack_watertight(p, r, tmin, tmax, t, u, v);
}

/// A pack's triangles, what the lane values would be (p0, e1, e2, or with
/// `corners` p0, p1, p2), for the closest hit among packs [first, first + n)
/// in (ray.tmin, ray.tmax): shrinks ray.tmax. `pack(k)` gives pack k (a
/// stored one, or one gathered from the scene). Lanes must match the layout.
template <int W, class Pack, class Lanes>
inline bool intersect_packs(const Pack& pack, std::uint32_t first, std::uint32_t n, const Lanes& lanes, Ray& ray, Hit& hit) {
  using F = simd::vfloat<W>;
  bool found = false;
  const F tmin = F::broadcast(ray.tmin);
  for (std::uint32_t k = first; k < first + n; ++k) {
    F t, u, v;
    const TriPack<W>& p = pack(k);
    const unsigned bits = pack_hits(p, lanes, tmin, F::broadcast(ray.tmax), t, u, v).bits();
    if (!bits) continue;
    int best = simd::first_bit(bits);
    for (unsigned b = bits & (bits - 1); b; b &= b - 1) {
      const int lane = simd::first_bit(b);
      if (t[lane] < t[best]) best = lane;
    }
    ray.tmax = t[best];
    hit = {t[best], p.id[best], u[best], v[best]};
    found = true;
  }
  return found;
}
/// Any hit among packs [first, first + n) in (ray.tmin, ray.tmax).
template <int W, class Pack, class Lanes>
inline bool occluded_packs(const Pack& pack, std::uint32_t first, std::uint32_t n, const Lanes& lanes, const Ray& ray) {
  using F = simd::vfloat<W>;
  const F tmin = F::broadcast(ray.tmin), tmax = F::broadcast(ray.tmax);
  for (std::uint32_t k = first; k < first + n; ++k) {
    F t, u, v;
    if (pack_hits(pack(k), lanes, tmin, tmax, t, u, v).any()) return true;
  }
  return false;
}

}  // namespace atracer
