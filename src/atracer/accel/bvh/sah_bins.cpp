#include "atracer/accel/bvh/sah_bins.h"

#include <algorithm>
#include <bit>

namespace atracer::sah {
namespace {

/// Half the surface areas of three boxes, one a lane (lane 3 is not
/// meaningful), each as Box4::half_area computes it.
f4 half_areas(const Box4& x, const Box4& y, const Box4& z) {
  const f4 dx = x.hi - x.lo, dy = y.hi - y.lo, dz = z.hi - z.lo;
  // The extents transposed: e0 holds each box's extent along x, e1 along y, e2 along z.
  const auto xy01 = __builtin_shufflevector(dx.v, dy.v, 0, 4, 1, 5);
  const auto xy2 = __builtin_shufflevector(dx.v, dy.v, 2, 6, 2, 6);
  const f4 e0(__builtin_shufflevector(xy01, dz.v, 0, 1, 4, 4)), e1(__builtin_shufflevector(xy01, dz.v, 2, 3, 5, 5)),
      e2(__builtin_shufflevector(xy2, dz.v, 0, 1, 6, 6));
  return e0 * e1 + e1 * e2 + e2 * e0;
}

/// sah_count of each lane's count, as floats.
f4 sah_weights(simd::vint<4>::native n, unsigned pack, int pack_shift) {
  if (pack == 0) return f4(__builtin_convertvector(n, f4::native));
  if (pack_shift >= 0) return f4(__builtin_convertvector((n + static_cast<int>(pack - 1)) >> pack_shift, f4::native));
  f4 w;
  for (int a = 0; a < 4; ++a) w.set(a, sah_count(static_cast<std::uint32_t>(n[a]), pack));
  return w;
}

}  // namespace

/// The cheapest bin boundary over the three axes (axis -1: none, e.g. all
/// centroids equal), with the children's boxes. The three axes are swept at
/// once, one a SIMD lane; the costs, and so the choice, are those of a
/// sweep of each axis in turn (the first cheapest in axis, then bin order).
Split best_split(const BuildConfig& config, const Box4& bounds, const Box4& cbounds, const Bins& bins, SweepScratch& sweep,
                 unsigned pack) {
  Split best;
  const unsigned nb = bins.nb;
  const float inv_area = 1.0f / std::max(bounds.half_area(), 1e-30f);
  const f4 extent = cbounds.hi - cbounds.lo;
  const int pack_shift = pack && std::has_single_bit(pack) ? std::countr_zero(pack) : -1;
  const Box4* ab[3] = {&bins.box[0], &bins.box[nb], &bins.box[2 * static_cast<std::size_t>(nb)]};
  const std::uint32_t* ac[3] = {&bins.count[0], &bins.count[nb], &bins.count[2 * static_cast<std::size_t>(nb)]};
  using i4 = simd::vint<4>::native;
  const i4 zero_i{0, 0, 0, 0};
  const f4 zero = f4::broadcast(0.0f);
  Box4 acc[3];
  i4 cnt = zero_i;
  for (unsigned b = nb - 1; b > 0; --b) {
    for (int a = 0; a < 3; ++a) acc[a].extend(ab[a][b]);
    cnt += i4{static_cast<int>(ac[0][b]), static_cast<int>(ac[1][b]), static_cast<int>(ac[2][b]), 0};
    sweep.area[b] = simd::select(simd::vmask<4>(cnt != zero_i), half_areas(acc[0], acc[1], acc[2]), zero);
    sweep.weight[b] = simd::select(simd::vmask<4>(cnt != zero_i), sah_weights(cnt, pack, pack_shift), zero);
  }
  // Lanes of axes with extent: the others never split.
  const i4 usable{extent[0] > 0 ? -1 : 0, extent[1] > 0 ? -1 : 0, extent[2] > 0 ? -1 : 0, 0};
  for (int a = 0; a < 3; ++a) acc[a] = Box4{};
  cnt = zero_i;
  f4 best_cost = f4::broadcast(kInfinity);
  i4 best_bin = zero_i;
  const f4 kt = f4::broadcast(config.cost_traversal), ki = f4::broadcast(config.cost_intersect), inv = f4::broadcast(inv_area);
  for (unsigned b = 0; b + 1 < nb; ++b) {
    for (int a = 0; a < 3; ++a) acc[a].extend(ab[a][b]);
    cnt += i4{static_cast<int>(ac[0][b]), static_cast<int>(ac[1][b]), static_cast<int>(ac[2][b]), 0};
    const f4 cost = kt + ki * inv * (half_areas(acc[0], acc[1], acc[2]) * sah_weights(cnt, pack, pack_shift) +
                                     sweep.area[b + 1] * sweep.weight[b + 1]);
    // A side without references is no split (on the right: a weight of 0 is a count of 0).
    const i4 ok = usable & (cnt != zero_i) & (sweep.weight[b + 1].v != zero.v);
    const i4 better = ok & (cost.v < best_cost.v);
    best_cost = simd::select(simd::vmask<4>(better), cost, best_cost);
    const i4 bin{static_cast<int>(b), static_cast<int>(b), static_cast<int>(b), static_cast<int>(b)};
    best_bin = (better & bin) | (~better & best_bin);
  }
  for (int a = 0; a < 3; ++a) {
    if (best_cost[a] < best.cost) {
      best.axis = a;
      best.bin = static_cast<unsigned>(best_bin[a]);
      best.cost = best_cost[a];
    }
  }
  if (best.axis >= 0) {
    const Box4* axis_bins = ab[best.axis];
    for (unsigned b = 0; b < nb; ++b) (b <= best.bin ? best.left : best.right).extend(axis_bins[b]);
  }
  return best;
}

}  // namespace atracer::sah
