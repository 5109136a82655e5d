// The split BVH's spatial binning (spatial_bins.h).
#include "atracer/accel/bvh/spatial_bins.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

#include "atracer/accel/common/parallel_build.h"

namespace atracer {
namespace sah {
namespace {

/// The boxes of a triangle's corners and edge crossings on either side of
/// the plane at `pos` on `axis`: unclipped.
void cut_corners(const Corners& t, int axis, float pos, Box4& l, Box4& r) {
  for (int i = 0; i < 3; ++i) {
    const f4 a = t.p[i], b = t.p[i == 2 ? 0 : i + 1];
    const float ad = a[axis], bd = b[axis];
    if (ad <= pos) l.extend(a);
    if (ad >= pos) r.extend(a);
    if ((ad < pos && bd > pos) || (ad > pos && bd < pos)) {
      f4 p = a + (b - a) * f4::broadcast((pos - ad) / (bd - ad));
      p.set(axis, pos);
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
  cut_corners(t, axis, pos, l, r);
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
/// its corners'). Only the bins' SAH reads these boxes (the references a
/// split makes come from split_parts, padded), so they need not be
/// conservative. Coordinates as scalars: the bins go across the lanes.
template <int A>
struct SortedCorners {
  float u[3], m[3], d_uw[3], d_um[3], d_mw[3];
  float inv_uw, inv_um, inv_mw;
  explicit SortedCorners(const Triangle& t) {
    Vec3 p0 = t.p0, p1 = t.p1, p2 = t.p2;
    if (p1[A] < p0[A]) std::swap(p0, p1);
    if (p2[A] < p1[A]) std::swap(p1, p2);
    if (p1[A] < p0[A]) std::swap(p0, p1);
    for (int c = 0; c < 3; ++c) {
      u[c] = p0[c], m[c] = p1[c];
      d_uw[c] = p2[c] - p0[c], d_um[c] = p1[c] - p0[c], d_mw[c] = p2[c] - p1[c];
    }
    // A zero extent gives an infinite inverse, which clamp01 takes (with a
    // NaN, 0 * inf) to 0 or 1; + 0 makes a -0 extent +0 (the sort may leave
    // -0 and +0 either way round), so that the inverse is +inf.
    inv_uw = 1.0f / (d_uw[A] + 0.0f), inv_um = 1.0f / (d_um[A] + 0.0f), inv_mw = 1.0f / (d_mw[A] + 0.0f);
  }
};

/// Bins of one axis as rows (lo and hi of x, y, z; structure of arrays), so
/// that the consecutive bins a reference spans take its parts as one
/// vector each; kW lanes of slack past the last bin for those stores.
constexpr int kW = simd::kWideLanes;
using FW = simd::vfloat<kW>;
struct SpatialRows {
  alignas(64) float lo[3][kSpatialBins + kW];
  alignas(64) float hi[3][kSpatialBins + kW];
  SpatialRows() {
    for (int c = 0; c < 3; ++c) {
      std::fill(std::begin(lo[c]), std::end(lo[c]), kInfinity);
      std::fill(std::begin(hi[c]), std::end(hi[c]), -kInfinity);
    }
  }
  Box4 box(unsigned b) const {
    return Box4{f4(f4::native{lo[0][b], lo[1][b], lo[2][b], 0.0f}), f4(f4::native{hi[0][b], hi[1][b], hi[2][b], 0.0f})};
  }
};

/// min(1, max(0, v)), a NaN to 0 (max returns its second operand then).
inline FW clamp01(FW v) { return simd::min(simd::max(v, FW::broadcast(0.0f)), FW::broadcast(1.0f)); }

/// The parts of the triangle `t` of the reference `r` in the
/// bins from `first` on, one a lane, those up to bin `last` added to `rows`:
/// each lane's the box of the triangle's crossings with its two planes
/// (lower x0, upper x1) and m between them, within the reference's box.
template <int A>
void bin_parts(const SortedCorners<A>& t, const Ref& r, unsigned first, unsigned last, float lo, float width,
               SpatialRows& rows) {
  FW lane;
  for (int i = 0; i < kW; ++i) lane.set(i, static_cast<float>(i));
  const FW fb = FW::broadcast(static_cast<float>(first)) + lane;
  // The planes as sweep_axis places them: lo + b * width.
  const FW x0 = FW::broadcast(lo) + fb * FW::broadcast(width);
  const FW x1 = FW::broadcast(lo) + (fb + FW::broadcast(1.0f)) * FW::broadcast(width);
  const FW ua = FW::broadcast(t.u[A]), ma = FW::broadcast(t.m[A]);
  const FW inv_uw = FW::broadcast(t.inv_uw), inv_um = FW::broadcast(t.inv_um), inv_mw = FW::broadcast(t.inv_mw);
  // Where along each edge the planes cross it (clamped: a plane below or
  // above the triangle takes its lowest or highest corner).
  const FW long0 = clamp01((x0 - ua) * inv_uw), long1 = clamp01((x1 - ua) * inv_uw);
  const auto below0 = x0 < ma, below1 = x1 < ma;
  const FW short0 = simd::select(below0, clamp01((x0 - ua) * inv_um), clamp01((x0 - ma) * inv_mw));
  const FW short1 = simd::select(below1, clamp01((x1 - ua) * inv_um), clamp01((x1 - ma) * inv_mw));
  const auto m_in = (x0 <= ma) & (ma <= x1);
  auto keep = fb <= FW::broadcast(static_cast<float>(last));
  FW plo[3], phi[3];
  const FW inf = FW::broadcast(kInfinity), neg_inf = FW::broadcast(-kInfinity);
  for (int c = 0; c < 3; ++c) {
    const FW u = FW::broadcast(t.u[c]), m = FW::broadcast(t.m[c]), duw = FW::broadcast(t.d_uw[c]);
    const FW dum = FW::broadcast(t.d_um[c]), dmw = FW::broadcast(t.d_mw[c]);
    const FW a0 = u + duw * long0, a1 = u + duw * long1;
    const FW s0 = simd::select(below0, u + dum * short0, m + dmw * short0);
    const FW s1 = simd::select(below1, u + dum * short1, m + dmw * short1);
    FW l = simd::min(simd::min(a0, a1), simd::min(s0, s1));
    FW h = simd::max(simd::max(a0, a1), simd::max(s0, s1));
    l = simd::min(l, simd::select(m_in, m, inf));
    h = simd::max(h, simd::select(m_in, m, neg_inf));
    plo[c] = simd::max(l, FW::broadcast(r.lo[c]));
    phi[c] = simd::min(h, FW::broadcast(r.hi[c]));
    keep = keep & (plo[c] <= phi[c]);
  }
  for (int c = 0; c < 3; ++c) {
    float* lo_row = rows.lo[c] + first;
    float* hi_row = rows.hi[c] + first;
    simd::min(FW::load(lo_row), simd::select(keep, plo[c], inf)).store(lo_row);
    simd::max(FW::load(hi_row), simd::select(keep, phi[c], neg_inf)).store(hi_row);
  }
}

/// One axis's bins: the parts' boxes as rows and the references entering
/// (their box's low end) and leaving (its high end) each bin.
struct AxisBins {
  SpatialRows rows;
  std::array<std::uint32_t, kSpatialBins> enter{}, exit{};
  /// Adds another's (unions and sums: the same whatever the order, up to
  /// the sign of a zero, which no area or cost sees).
  void merge(const AxisBins& o) {
    for (int c = 0; c < 3; ++c)
      for (unsigned b = 0; b < kSpatialBins; ++b) {
        rows.lo[c][b] = std::min(rows.lo[c][b], o.rows.lo[c][b]);
        rows.hi[c][b] = std::max(rows.hi[c][b], o.rows.hi[c][b]);
      }
    for (unsigned b = 0; b < kSpatialBins; ++b) enter[b] += o.enter[b], exit[b] += o.exit[b];
  }
};

/// Where axis A's bins lie: kSpatialBins over the node's box (none where it is flat).
struct AxisGrid {
  float lo = 0, width = 0, inv_width = 0;
  bool usable = false;
  AxisGrid(const Box4& bounds, int a) {
    lo = bounds.lo[a];
    const float extent = bounds.hi[a] - lo;
    usable = extent > 0;
    width = extent / static_cast<float>(kSpatialBins), inv_width = 1.0f / width;
  }
  /// The bin of coordinate x, clamped (a NaN to bin 0: std::clamp would
  /// pass it on to an undefined conversion).
  unsigned bin_of(float x) const {
    const float b = std::floor((x - lo) * inv_width);
    if (!(b > 0.0f)) return 0;
    return b >= static_cast<float>(kSpatialBins - 1) ? kSpatialBins - 1 : static_cast<unsigned>(b);
  }
};

/// Bins `refs` on axis A into `out`.
template <int A>
void bin_axis(std::span<const Triangle> tris, std::span<const Ref> refs, const AxisGrid& g, AxisBins& out) {
  SpatialRows& rows = out.rows;
  for (const Ref& r : refs) {
    const unsigned b0 = g.bin_of(r.lo[A]), b1 = g.bin_of(r.hi[A]);
    ++out.enter[b0];
    ++out.exit[b1];
    if (b0 == b1) {
      for (int c = 0; c < 3; ++c) {
        rows.lo[c][b0] = std::min(rows.lo[c][b0], r.lo[c]);
        rows.hi[c][b0] = std::max(rows.hi[c][b0], r.hi[c]);
      }
      continue;
    }
    // Each bin's part (the reference's box may be a part already).
    const SortedCorners<A> t(tris[r.id()]);
    for (unsigned b = b0; b <= b1; b += kW) bin_parts(t, r, b, b1, g.lo, g.width, rows);
  }
}

/// The cheapest cut of axis A's bins, into `best` where cheaper.
void sweep_axis(int axis, const AxisBins& bins, const AxisGrid& g, const BuildConfig& config, unsigned pack, float inv_area,
                SpatialSplit& best) {
  std::array<Box4, kSpatialBins> box;
  for (unsigned b = 0; b < kSpatialBins; ++b) box[b] = bins.rows.box(b);
  // Right sides from the top, then each cut's cost.
  std::array<float, kSpatialBins> right_area{};
  std::array<std::uint32_t, kSpatialBins> right_count{};
  Box4 acc;
  std::uint32_t cnt = 0;
  for (unsigned b = kSpatialBins - 1; b > 0; --b) {
    acc.extend(box[b]);
    cnt += bins.exit[b];
    right_area[b] = is_empty(acc) ? 0.0f : acc.half_area();
    right_count[b] = cnt;
  }
  acc = Box4{};
  cnt = 0;
  for (unsigned b = 0; b + 1 < kSpatialBins; ++b) {
    acc.extend(box[b]);
    cnt += bins.enter[b];
    if (cnt == 0 || right_count[b + 1] == 0) continue;
    const float left_area = is_empty(acc) ? 0.0f : acc.half_area();
    const float cost = config.cost_traversal + config.cost_intersect * inv_area *
                                                   (left_area * sah_count(cnt, pack) +
                                                    right_area[b + 1] * sah_count(right_count[b + 1], pack));
    if (cost < best.cost) best = {axis, b, cost, g.lo + static_cast<float>(b + 1) * g.width};
  }
}

/// The three axes' bins of `refs`.
void bin_all(std::span<const Triangle> tris, std::span<const Ref> refs, const std::array<AxisGrid, 3>& grid,
             std::array<AxisBins, 3>& out) {
  if (grid[0].usable) bin_axis<0>(tris, refs, grid[0], out[0]);
  if (grid[1].usable) bin_axis<1>(tris, refs, grid[1], out[1]);
  if (grid[2].usable) bin_axis<2>(tris, refs, grid[2], out[2]);
}

}  // namespace

SpatialSplit best_spatial(std::span<const Triangle> tris, std::span<const Ref> refs, const Box4& bounds, const BuildConfig& config,
                          unsigned pack, unsigned threads) {
  const std::array<AxisGrid, 3> grid{AxisGrid(bounds, 0), AxisGrid(bounds, 1), AxisGrid(bounds, 2)};
  std::array<AxisBins, 3> bins;
  const auto n = static_cast<std::uint32_t>(refs.size());
  if (threads > 1 && n > kBuildChunk) {
    // Each chunk's bins, merged (unions and sums: the same bins as one pass).
    std::vector<std::array<AxisBins, 3>> parts((n + kBuildChunk - 1) / kBuildChunk);
    for_build_chunks(0, n, threads, [&](std::size_t c, std::uint32_t b, std::uint32_t e) {
      bin_all(tris, refs.subspan(b, e - b), grid, parts[c]);
    });
    for (const auto& part : parts)
      for (int a = 0; a < 3; ++a) bins[a].merge(part[a]);
  } else {
    bin_all(tris, refs, grid, bins);
  }
  SpatialSplit best;
  const float inv_area = 1.0f / std::max(bounds.half_area(), 1e-30f);
  for (int a = 0; a < 3; ++a)
    if (grid[a].usable) sweep_axis(a, bins[a], grid[a], config, pack, inv_area, best);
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
