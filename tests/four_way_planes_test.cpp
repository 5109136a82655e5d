// The plane rules of the interval hierarchies' build (four_way_planes.h) on
// hand-made bins, against brute force over every placement of the planes.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <functional>
#include <random>
#include <vector>

#include "atracer/accel/sbih/four_way_planes.h"

namespace atracer::four_way {
namespace {

/// nb bins along x at [b, b + 1), each with a random count (some empty) and a
/// random box inside its slab; fixed seed.
std::vector<Bin> random_bins(unsigned nb, std::mt19937& rng, float empty_fraction = 0.3f) {
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  std::vector<Bin> bins(nb);
  for (unsigned b = 0; b < nb; ++b) {
    if (u(rng) < empty_fraction) continue;
    bins[b].count = 1 + static_cast<std::uint32_t>(u(rng) * 20.0f);
    const float x0 = static_cast<float>(b) + 0.5f * u(rng), x1 = static_cast<float>(b) + 0.5f + 0.5f * u(rng);
    bins[b].bounds.extend(Vec3{x0, u(rng) * 3.0f, u(rng)});
    bins[b].bounds.extend(Vec3{x1, 3.0f + u(rng) * 3.0f, 1.0f + u(rng)});
  }
  return bins;
}

float group_cost(const std::vector<Bin>& bins, unsigned b0, unsigned b1) {
  BBox box;
  std::uint32_t n = 0;
  for (unsigned b = b0; b <= b1; ++b) { box.extend(bins[b].bounds); n += bins[b].count; }
  return n ? box.half_area() * static_cast<float>(n) : 0.0f;
}

/// The cost of the groups that `last` (width - 1 entries) makes, by Choice's own reading of it.
float cost_of(const std::vector<Bin>& bins, unsigned width, const unsigned* last, unsigned* groups_used = nullptr) {
  Choice c;
  c.width = width;
  std::copy(last, last + width - 1, c.last);
  std::vector<BBox> box(width);
  std::vector<std::uint32_t> n(width, 0);
  for (unsigned b = 0; b < bins.size(); ++b) {
    const unsigned g = c.group_of_bin(b);
    box[g].extend(bins[b].bounds);
    n[g] += bins[b].count;
  }
  float cost = 0;
  unsigned used = 0;
  for (unsigned g = 0; g < width; ++g)
    if (n[g]) { cost += box[g].half_area() * static_cast<float>(n[g]); ++used; }
  if (groups_used) *groups_used = used;
  return cost;
}

/// The cheapest cover of the bins by 2 to `width` contiguous groups, over every placement.
float brute_force_best(const std::vector<Bin>& bins, unsigned width) {
  const auto nb = static_cast<unsigned>(bins.size());
  float best = kInfinity;
  auto nonempty = [&](unsigned b0, unsigned b1) {
    return std::any_of(bins.begin() + b0, bins.begin() + b1 + 1, [](const Bin& b) { return b.count > 0; });
  };
  // Group g starts at `start`; the last group takes the rest.
  std::function<void(unsigned, unsigned, float, unsigned)> rec = [&](unsigned g, unsigned start, float acc, unsigned used) {
    if (start == nb || g == width - 1) {
      if (start < nb) {
        acc += group_cost(bins, start, nb - 1);
        used += nonempty(start, nb - 1) ? 1 : 0;
      }
      if (used >= 2) best = std::min(best, acc);
      return;
    }
    for (unsigned end = start; end < nb; ++end)
      rec(g + 1, end + 1, acc + group_cost(bins, start, end), used + (nonempty(start, end) ? 1 : 0));
  };
  rec(0, 0, 0.0f, 0);
  return best;
}

TEST(FourWayPlanes, BestSplitIsTheCheapestOfEveryPlane) {
  std::mt19937 rng(11);
  for (int trial = 0; trial < 200; ++trial) {
    const unsigned nb = 2 + static_cast<unsigned>(rng() % 15);
    const std::vector<Bin> bins = random_bins(nb, rng);
    std::vector<float> ra(nb);
    std::vector<std::uint32_t> rc(nb);
    unsigned split = 0;
    float cost = 0;
    const bool found = best_split(bins.data(), 0, nb - 1, split, cost, ra.data(), rc.data());
    float best = kInfinity;
    for (unsigned s = 0; s + 1 < nb; ++s) {
      const float l = group_cost(bins, 0, s), r = group_cost(bins, s + 1, nb - 1);
      if (l > 0 && r > 0) best = std::min(best, l + r);
    }
    ASSERT_EQ(found, best < kInfinity) << "trial " << trial;
    if (!found) continue;
    EXPECT_NEAR(cost, best, 1e-4f * best) << "trial " << trial;
    EXPECT_NEAR(group_cost(bins, 0, split) + group_cost(bins, split + 1, nb - 1), cost, 1e-4f * cost) << "trial " << trial;
    EXPECT_NEAR(range_cost(bins.data(), 0, nb - 1), group_cost(bins, 0, nb - 1), 1e-4f * cost);
  }
}

TEST(FourWayPlanes, TheDynamicProgrammeFindsTheCheapestPlanes) {
  std::mt19937 rng(12);
  for (const unsigned width : {4u, 8u}) {
    for (int trial = 0; trial < 60; ++trial) {
      const unsigned nb = 3 + static_cast<unsigned>(rng() % (width == 4 ? 12 : 8));
      const std::vector<Bin> bins = random_bins(nb, rng);
      Scratch s(nb, false);
      float cost = 0;
      unsigned last[kMaxIntervalWidth - 1];
      const bool ok = optimal_planes(bins.data(), nb, width, 0, nullptr, 0.0f, s, cost, last);
      const auto nonempty = std::count_if(bins.begin(), bins.end(), [](const Bin& b) { return b.count > 0; });
      ASSERT_EQ(ok, nonempty >= 2) << "width " << width << " trial " << trial;
      if (!ok) continue;
      const float best = brute_force_best(bins, width);
      EXPECT_NEAR(cost, best, 1e-4f * best) << "width " << width << " trial " << trial;
      unsigned used = 0;
      EXPECT_NEAR(cost_of(bins, width, last, &used), cost, 1e-4f * cost) << "the planes it returns make the cost it returns";
      EXPECT_GE(used, 2u);
      for (unsigned g = 1; g + 1 < width; ++g) EXPECT_LE(last[g - 1], last[g]) << "planes in order along the axis";
    }
  }
}

TEST(FourWayPlanes, TheThesisRuleSplitsThenSplitsEachSide) {
  std::mt19937 rng(13);
  for (int trial = 0; trial < 100; ++trial) {
    const unsigned nb = 4 + static_cast<unsigned>(rng() % 13);
    const std::vector<Bin> bins = random_bins(nb, rng, 0.1f);
    Scratch s(nb, false);
    float cost = 0;
    unsigned last[kMaxIntervalWidth - 1];
    if (!thesis_planes(bins.data(), nb, 4, s, cost, last)) continue;
    // The middle plane is the best single split; each side's plane is that side's best split.
    unsigned split = 0;
    float c = 0;
    ASSERT_TRUE(best_split(bins.data(), 0, nb - 1, split, c, s.right_area.data(), s.right_count.data()));
    EXPECT_EQ(last[1], split) << "trial " << trial;
    unsigned side = 0;
    if (best_split(bins.data(), 0, split, side, c, s.right_area.data(), s.right_count.data())) EXPECT_EQ(last[0], side);
    else EXPECT_EQ(last[0], split);
    if (best_split(bins.data(), split + 1, nb - 1, side, c, s.right_area.data(), s.right_count.data())) EXPECT_EQ(last[2], side);
    else EXPECT_EQ(last[2], nb - 1);
    EXPECT_NEAR(cost_of(bins, 4, last), cost, 1e-4f * cost) << "trial " << trial;
    // Never cheaper than the best placement, which the dynamic programme finds.
    EXPECT_GE(cost, brute_force_best(bins, 4) * (1 - 1e-4f));
  }
}

TEST(FourWayPlanes, TheRegionRulesPriceTheClippedRegion) {
  BBox region;
  region.extend(Vec3{0, 0, 0});
  region.extend(Vec3{10, 2, 3});
  const RegionArea area(region, 0);
  // Clipped to [2, 5] on x: 3 x (2 + 3) + 2 x 3.
  EXPECT_FLOAT_EQ(area(2, 5), 3.0f * 5.0f + 6.0f);
  EXPECT_FLOAT_EQ(area(-4, 20), 10.0f * 5.0f + 6.0f) << "an interval wider than the region is clipped to it";
  EXPECT_FLOAT_EQ(area(11, 12), 6.0f) << "outside the region only the cross-section remains";
  EXPECT_TRUE(clipped_rule(FourWaySplit::interval));
  EXPECT_TRUE(clipped_rule(FourWaySplit::wide));
  EXPECT_FALSE(clipped_rule(FourWaySplit::thesis));
}

TEST(FourWayPlanes, ChoiceSortsReferencesIntoTheGroupsOfItsPlanes) {
  Choice c;
  c.axis = 0;
  c.width = 4;
  c.lo = 0;
  c.nb = 8;
  c.k = 1;
  c.last[0] = 1;
  c.last[1] = 1;  // group 1 empty
  c.last[2] = 5;
  const unsigned expect[8] = {0, 0, 2, 2, 2, 2, 3, 3};
  for (unsigned b = 0; b < 8; ++b) {
    EXPECT_EQ(c.group_of_bin(b), expect[b]) << "bin " << b;
    PrimRef r;
    r.centroid = Vec3{static_cast<float>(b) + 0.5f, 0, 0};
    r.bounds.extend(r.centroid);
    EXPECT_EQ(c.group(r), expect[b]);
  }
  // With a wide group at position 1 the plane groups are numbered around it.
  c.wide_group = true;
  c.wide_pos = 1;
  c.extent = 8;
  c.last[1] = 5;
  PrimRef wide;
  wide.centroid = Vec3{4, 0, 0};
  wide.bounds.extend(Vec3{0, 0, 0});
  wide.bounds.extend(Vec3{8, 0, 0});
  EXPECT_EQ(c.group(wide), 1u);
  PrimRef narrow;
  narrow.centroid = Vec3{0.5f, 0, 0};
  narrow.bounds.extend(narrow.centroid);
  EXPECT_EQ(c.group(narrow), 0u);
  narrow.centroid = Vec3{7.5f, 0, 0};
  EXPECT_EQ(c.group(narrow), 3u);
}

}  // namespace
}  // namespace atracer::four_way
