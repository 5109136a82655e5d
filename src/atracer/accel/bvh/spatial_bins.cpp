// The split BVH's spatial binning (spatial_bins.h).
#include "atracer/accel/bvh/spatial_bins.h"

#include <algorithm>
#include <array>
#include <cmath>

namespace atracer {
namespace sah {
namespace {

/// Where an axis is known only at run time (cut_corners' A).
constexpr int kAnyAxis = -1;

/// The boxes of a triangle's corners and edge crossings on either side of
/// the plane at `pos` on axis A (or, A = kAnyAxis, on `axis`): unclipped.
/// An axis known at compile time keeps each lane's read out of memory.
template <int A>
void cut_corners(const Corners& t, int axis, float pos, Box4& l, Box4& r) {
  const int ax = A == kAnyAxis ? axis : A;
  for (int i = 0; i < 3; ++i) {
    const f4 a = t.p[i], b = t.p[i == 2 ? 0 : i + 1];
    const float ad = a[ax], bd = b[ax];
    if (ad <= pos) l.extend(a);
    if (ad >= pos) r.extend(a);
    if ((ad < pos && bd > pos) || (ad > pos && bd < pos)) {
      f4 p = a + (b - a) * f4::broadcast((pos - ad) / (bd - ad));
      p.set(ax, pos);
      l.extend(p);
      r.extend(p);
    }
  }
}

/// A part's box a few ulps out (the crossings are rounded), then within
/// `box` and on its side of the plane; empty where nothing is left.
void finish(Box4& x, const Box4& box, int axis, float pos, bool is_left) {
  if (is_empty(x)) {
    x = Box4{};
    return;
  }
  const f4 pad = f4::broadcast(kBoundsPadRelative) * simd::max(simd::abs(x.lo), simd::abs(x.hi)) + f4::broadcast(kBoundsPadAbsolute);
  x.lo = simd::max(x.lo - pad, box.lo);
  x.hi = simd::min(x.hi + pad, box.hi);
  if (is_left) x.hi.set(axis, std::min(x.hi[axis], pos));
  else x.lo.set(axis, std::max(x.lo[axis], pos));
  if (is_empty(x)) x = Box4{};
}

}  // namespace

void split_parts(const Corners& t, const Box4& box, int axis, float pos, Box4& left, Box4& right) {
  Box4 l, r;
  cut_corners<kAnyAxis>(t, axis, pos, l, r);
  finish(l, box, axis, pos, true);
  finish(r, box, axis, pos, false);
  left = l;
  right = r;
}

namespace {

/// A triangle as the spatial binning cuts it on axis A: its corners sorted
/// by their A coordinate (u <= m <= w), so that a plane between u and w
/// crosses the long edge u-w and one short edge (u-m below m, m-w above).
/// The part of the triangle between two planes is then the box of the four
/// crossings and of m where m lies between them (a convex polygon's box is
/// its corners'); each plane's crossings serve the bins on both its sides.
/// Only the bins' SAH reads these boxes (the references a split makes come
/// from split_parts, padded), so they need not be conservative.
template <int A>
struct SortedCorners {
  f4 u, m, w, d_uw, d_um, d_mw;
  float ua, ma, inv_uw, inv_um, inv_mw;
  explicit SortedCorners(const Triangle& t) {
    f4 p0 = lanes(t.p0), p1 = lanes(t.p1), p2 = lanes(t.p2);
    if (p1[A] < p0[A]) std::swap(p0, p1);
    if (p2[A] < p1[A]) std::swap(p1, p2);
    if (p1[A] < p0[A]) std::swap(p0, p1);
    u = p0, m = p1, w = p2;
    d_uw = w - u, d_um = m - u, d_mw = w - m;
    ua = u[A], ma = m[A];
    const float wa = w[A];
    // A zero extent gives an infinite inverse: the clamp below takes a
    // NaN (0 * inf) to 0 and an infinity to 0 or 1.
    inv_uw = 1.0f / (wa - ua), inv_um = 1.0f / (ma - ua), inv_mw = 1.0f / (wa - ma);
  }
  static float clamp01(float v) { return std::min(1.0f, std::max(0.0f, v)); }
  /// The points where the plane at x meets the triangle's boundary: u (or w)
  /// twice where the plane passes below (above) the whole triangle.
  void cross(float x, f4& a, f4& b) const {
    a = u + d_uw * f4::broadcast(clamp01((x - ua) * inv_uw));
    b = x < ma ? u + d_um * f4::broadcast(clamp01((x - ua) * inv_um)) : m + d_mw * f4::broadcast(clamp01((x - ma) * inv_mw));
  }
};

/// best_spatial on axis A: the cheapest cut, into `best` where cheaper.
template <int A>
void best_on_axis(std::span<const Triangle> tris, std::span<const Ref> refs, const Box4& bounds, const BuildConfig& config,
                  unsigned pack, float inv_area, SpatialSplit& best) {
  const float lo = bounds.lo[A], extent = bounds.hi[A] - lo;
  if (!(extent > 0)) return;
  const float width = extent / static_cast<float>(kSpatialBins), inv_width = 1.0f / width;
  std::array<Box4, kSpatialBins> box{};
  std::array<std::uint32_t, kSpatialBins> enter{}, exit{};
  auto bin_of = [&](float x) {
    const float b = std::floor((x - lo) * inv_width);
    return static_cast<unsigned>(std::clamp(b, 0.0f, static_cast<float>(kSpatialBins - 1)));
  };
  for (const Ref& r : refs) {
    const unsigned b0 = bin_of(r.lo[A]), b1 = bin_of(r.hi[A]);
    ++enter[b0];
    ++exit[b1];
    if (b0 == b1) {
      box[b0].extend(r.lo, r.hi);
      continue;
    }
    // Each bin's part: the crossings of its two planes (and m between
    // them), within the reference's box, which may be a part already.
    const SortedCorners<A> t(tris[r.id()]);
    float x0 = lo + static_cast<float>(b0) * width;
    f4 c0, c1;
    t.cross(x0, c0, c1);
    for (unsigned b = b0; b <= b1; ++b) {
      const float x1 = lo + static_cast<float>(b + 1) * width;
      f4 n0, n1;
      t.cross(x1, n0, n1);
      Box4 part;
      part.extend(c0);
      part.extend(c1);
      part.extend(n0);
      part.extend(n1);
      if (t.ma >= x0 && t.ma <= x1) part.extend(t.m);
      part.lo = simd::max(part.lo, r.lo);
      part.hi = simd::min(part.hi, r.hi);
      if (!is_empty(part)) box[b].extend(part);
      c0 = n0, c1 = n1, x0 = x1;
    }
  }
  // Sweep: right sides from the top, then each cut's cost.
  std::array<float, kSpatialBins> right_area{};
  std::array<std::uint32_t, kSpatialBins> right_count{};
  Box4 acc;
  std::uint32_t cnt = 0;
  for (unsigned b = kSpatialBins - 1; b > 0; --b) {
    acc.extend(box[b]);
    cnt += exit[b];
    right_area[b] = is_empty(acc) ? 0.0f : acc.half_area();
    right_count[b] = cnt;
  }
  acc = Box4{};
  cnt = 0;
  for (unsigned b = 0; b + 1 < kSpatialBins; ++b) {
    acc.extend(box[b]);
    cnt += enter[b];
    if (cnt == 0 || right_count[b + 1] == 0) continue;
    const float left_area = is_empty(acc) ? 0.0f : acc.half_area();
    const float cost = config.cost_traversal + config.cost_intersect * inv_area *
                                                   (left_area * sah_count(cnt, pack) +
                                                    right_area[b + 1] * sah_count(right_count[b + 1], pack));
    if (cost < best.cost) best = {A, b, cost, lo + static_cast<float>(b + 1) * width};
  }
}

}  // namespace

SpatialSplit best_spatial(std::span<const Triangle> tris, std::span<const Ref> refs, const Box4& bounds, const BuildConfig& config,
                          unsigned pack) {
  SpatialSplit best;
  const float inv_area = 1.0f / std::max(bounds.half_area(), 1e-30f);
  best_on_axis<0>(tris, refs, bounds, config, pack, inv_area, best);
  best_on_axis<1>(tris, refs, bounds, config, pack, inv_area, best);
  best_on_axis<2>(tris, refs, bounds, config, pack, inv_area, best);
  return best;
}

}  // namespace sah

void split_bounds(const Triangle& t, const BBox& box, int axis, float pos, BBox& left, BBox& right) {
  sah::Box4 b;
  b.lo = sah::lanes(box.lo);
  b.hi = sah::lanes(box.hi);
  sah::Box4 l, r;
  sah::split_parts(sah::Corners(t), b, axis, pos, l, r);
  left = sah::is_empty(l) ? BBox{} : l.bbox();
  right = sah::is_empty(r) ? BBox{} : r.bbox();
}

}  // namespace atracer
