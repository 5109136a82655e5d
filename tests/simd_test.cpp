// simd.h against scalar references, lane by lane, at every width: the
// intrinsic paths (movemask, minps/maxps, blendv, gather, gather_xyz) and the 8-lane
// halves that stand in for 16-lane registers on AVX2 must give exactly what
// the per-lane definitions give, NaN, signed zeros and infinities included.
#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include "atracer/simd/simd.h"
#include "atracer/util/rng.h"

namespace atracer::test {
namespace {

/// Random lanes, one in four a special value (NaN, +-0, +-inf, the largest float).
std::vector<float> lanes(Rng& rng, int n) {
  const float special[] = {std::numeric_limits<float>::quiet_NaN(), 0.0f, -0.0f, std::numeric_limits<float>::infinity(),
                           -std::numeric_limits<float>::infinity(), std::numeric_limits<float>::max()};
  std::vector<float> v(static_cast<std::size_t>(n));
  for (float& x : v) {
    const float u = rng.uniform(0, 1);
    x = u < 0.25f ? special[static_cast<int>(u * 24) % 6] : rng.uniform(-10, 10);
  }
  return v;
}

bool same_bits(float a, float b) { return std::bit_cast<std::uint32_t>(a) == std::bit_cast<std::uint32_t>(b); }

template <int N>
void check_operations() {
  SCOPED_TRACE(N);
  using F = simd::vfloat<N>;
  Rng rng(1234 + N);
  for (int round = 0; round < 2000; ++round) {
    const std::vector<float> a = lanes(rng, N), b = lanes(rng, N);
    const F va = F::load(a.data()), vb = F::load(b.data());
    const simd::vmask<N> lt = va < vb, le = va <= vb;
    unsigned expect_bits = 0;
    for (int i = 0; i < N; ++i) expect_bits |= (a[i] < b[i] ? 1u : 0u) << i;
    ASSERT_EQ(lt.bits(), expect_bits) << "round " << round;
    EXPECT_EQ(lt.any(), expect_bits != 0);
    EXPECT_EQ(lt.none(), expect_bits == 0);
    EXPECT_EQ(lt.all(), expect_bits == (1u << N) - 1u);
    const F mn = simd::min(va, vb), mx = simd::max(va, vb), sel = simd::select(le, va, vb), ab = simd::abs(va);
    for (int i = 0; i < N; ++i) {
      // x86 minps/maxps: the second operand unless the first compares less (greater).
      ASSERT_TRUE(same_bits(mn[i], a[i] < b[i] ? a[i] : b[i])) << "min lane " << i << ": " << a[i] << ", " << b[i];
      ASSERT_TRUE(same_bits(mx[i], a[i] > b[i] ? a[i] : b[i])) << "max lane " << i << ": " << a[i] << ", " << b[i];
      ASSERT_TRUE(same_bits(sel[i], a[i] <= b[i] ? a[i] : b[i])) << "select lane " << i;
      ASSERT_TRUE(same_bits(ab[i], std::fabs(a[i]))) << "abs lane " << i;
      ASSERT_EQ(le[i], a[i] <= b[i]);
    }
    // Reductions are defined for lanes that are not NaN.
    std::vector<float> c = a;
    for (float& x : c)
      if (std::isnan(x)) x = 1.5f;
    const F vc = F::load(c.data());
    float lo = c[0], hi = c[0];
    for (float x : c) lo = std::min(lo, x), hi = std::max(hi, x);
    EXPECT_EQ(simd::reduce_min(vc), lo);
    EXPECT_EQ(simd::reduce_max(vc), hi);
  }
}

template <int N>
void check_broadcast_gather_truncate() {
  SCOPED_TRACE(N);
  using F = simd::vfloat<N>;
  using I = simd::vint<N>;
  std::vector<float> table(100);
  for (std::size_t i = 0; i < table.size(); ++i) table[i] = static_cast<float>(i) * 0.5f - 7.25f;
  Rng rng(99 + N);
  for (int round = 0; round < 200; ++round) {
    std::vector<std::int32_t> idx(N);
    std::vector<float> x(N);
    for (int i = 0; i < N; ++i) {
      idx[static_cast<std::size_t>(i)] = static_cast<std::int32_t>(rng.uniform(0, 99.99f));
      x[static_cast<std::size_t>(i)] = rng.uniform(-1e6f, 1e6f);
    }
    const F g = simd::gather(table.data(), I::load(idx.data()));
    const I t = simd::truncate(F::load(x.data()));
    for (int i = 0; i < N; ++i) {
      ASSERT_EQ(g[i], table[static_cast<std::size_t>(idx[static_cast<std::size_t>(i)])]);
      ASSERT_EQ(t[i], static_cast<std::int32_t>(x[static_cast<std::size_t>(i)]));
    }
  }
  const F z = F::broadcast(-0.0f), n = F::broadcast(std::numeric_limits<float>::quiet_NaN());
  for (int i = 0; i < N; ++i) {
    EXPECT_TRUE(same_bits(z[i], -0.0f));
    EXPECT_TRUE(std::isnan(n[i]));
  }
}

/// gather_xyz against the per-lane definition, with the array's last point
/// in some packs: the array is exactly 3 * points floats on the heap, so a
/// load past its last z fails under ASan.
template <int N>
void check_gather_xyz() {
  SCOPED_TRACE(N);
  Rng rng(7 + N);
  for (const int points : {1, 5, 37}) {
    std::vector<float> xyz(static_cast<std::size_t>(points) * 3);
    for (std::size_t i = 0; i < xyz.size(); ++i) xyz[i] = rng.uniform(-100, 100);
    xyz.back() = -0.0f;
    for (int round = 0; round < 100; ++round) {
      std::int32_t idx[N];
      for (int i = 0; i < N; ++i)
        idx[i] = i == round % N ? points - 1 : static_cast<std::int32_t>(rng.uniform(0, static_cast<float>(points) - 0.01f));
      simd::vfloat<N> out[3];
      simd::gather_xyz(xyz.data(), idx, out);
      for (int i = 0; i < N; ++i)
        for (int a = 0; a < 3; ++a)
          ASSERT_TRUE(same_bits(out[a][i], xyz[static_cast<std::size_t>(idx[i]) * 3 + static_cast<std::size_t>(a)]))
              << "lane " << i << " axis " << a << " point " << idx[i] << " of " << points;
    }
  }
}

TEST(Simd, GatherXyzLoadsEachLanesPointAtEveryWidth) {
  check_gather_xyz<4>();
  check_gather_xyz<8>();
  check_gather_xyz<16>();
}

TEST(Simd, LoadXyzAndStoreXyzTouchExactlyThreeFloats) {
  // Heap arrays of exactly three floats: ASan reports a read or write past p[2].
  const auto src = std::make_unique<float[]>(3);
  src[0] = 1.5f;
  src[1] = -2.25f;
  src[2] = 3e30f;
  const simd::vfloat<4> a = simd::load_xyz(src.get());
  EXPECT_EQ(a[0], 1.5f);
  EXPECT_EQ(a[1], -2.25f);
  EXPECT_EQ(a[2], 3e30f);
  EXPECT_EQ(a[3], 0.0f);
  // Stored into the middle of a row, the floats either side keep their values.
  float row[5] = {7.0f, 7.0f, 7.0f, 7.0f, 7.0f};
  simd::store_xyz(row + 1, a + simd::vfloat<4>::broadcast(1.0f));
  EXPECT_EQ(row[0], 7.0f);
  EXPECT_EQ(row[1], 2.5f);
  EXPECT_EQ(row[2], -1.25f);
  EXPECT_EQ(row[3], 3e30f + 1.0f);
  EXPECT_EQ(row[4], 7.0f);
  const auto dst = std::make_unique<float[]>(3);
  simd::store_xyz(dst.get(), a);
  EXPECT_EQ(dst[0], 1.5f);
  EXPECT_EQ(dst[1], -2.25f);
  EXPECT_EQ(dst[2], 3e30f);
}

TEST(Simd, EveryOperationAgreesWithItsPerLaneDefinitionAtEveryWidth) {
  check_operations<4>();
  check_operations<8>();
  check_operations<16>();
}

TEST(Simd, BroadcastGatherAndTruncateAtEveryWidth) {
  check_broadcast_gather_truncate<4>();
  check_broadcast_gather_truncate<8>();
  check_broadcast_gather_truncate<16>();
}

}  // namespace
}  // namespace atracer::test
