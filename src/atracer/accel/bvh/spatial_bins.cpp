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

/// The cut the binning makes: split_parts without the few ulps of padding
/// (the bins only weigh the SAH; the references a split makes are padded),
/// on axis A known at compile time (a lane chosen at run time goes through
/// memory). `box` must not be empty; empty parts come back empty.
template <int A>
void cut(const Corners& t, const Box4& box, float pos, Box4& left, Box4& right) {
  Box4 l, r;
  cut_corners<A>(t, A, pos, l, r);
  left.lo = simd::max(l.lo, box.lo);
  left.hi = simd::min(l.hi, box.hi);
  right.lo = simd::max(r.lo, box.lo);
  right.hi = simd::min(r.hi, box.hi);
}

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
    // Cut at each bin boundary in turn, the rest going on to the next bin.
    const Corners t(tris[r.id()]);
    Box4 rest{r.lo, r.hi};
    for (unsigned b = b0; b < b1; ++b) {
      Box4 part, next;
      cut<A>(t, rest, lo + static_cast<float>(b + 1) * width, part, next);
      if (!is_empty(part)) box[b].extend(part);
      if (is_empty(next)) break;
      rest = next;
      if (b + 1 == b1) box[b1].extend(rest);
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
