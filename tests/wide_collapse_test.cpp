// The wide collapse (common/wide_collapse.h) that sbvh and bvh8 build from:
// its cover of the binary tree, its adoption order and its slot orders.
#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>
#include <map>
#include <set>
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/accel/bvh/binned_sah.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/accel/common/wide_collapse.h"
#include "atracer/accel/sbvh/sbvh.h"
#include "atracer/scene/procedural.h"
#include "test_util.h"

namespace atracer::test {
namespace {

TEST(Sbvh, CollapsesToAboutAQuarterOfTheBinaryNodes) {
  const Scene s = make_random_triangles(20000, 7);
  const FrameData f(s, 0);
  Sbvh q;
  q.build(f.view(), BuildConfig{});
  auto bvh = make_accel("bvh");
  bvh->build(f.view(), BuildConfig{});
  const double inner_binary = static_cast<double>(bvh->node_count()) / 2;  // about half the nodes are leaves
  EXPECT_LT(static_cast<double>(q.node_count()), 0.75 * inner_binary);
  EXPECT_GT(static_cast<double>(q.node_count()), 0.25 * inner_binary);
}

/// collapse_wide: every binary node is a slot of one wide node or adopted
/// by one; each wide node adopts count - 1 binary inner nodes (its own root
/// included); and the largest child is adopted first, so every adopted node
/// (below the wide node's root) is at least as large as any inner slot left.
TEST(WideCollapse, AdoptsTheLargestChildFirstAndCoversTheBinaryTree) {
  const Scene s = make_random_triangles(20000, 7);
  const FrameData f(s, 0);
  BuildConfig c;
  c.max_leaf = 4;
  BinaryTree tree;
  build_binned_sah(make_prim_refs(f.view()), c, tree);
  WideTree<8> wide;
  collapse_wide(tree, wide);
  ASSERT_FALSE(wide.nodes.empty());
  std::vector<std::uint32_t> root_of(wide.nodes.size(), kInvalidId);
  root_of[0] = 0;
  std::vector<int> seen(tree.nodes.size(), 0);
  std::size_t inner_binary = 0;
  for (const BvhNode& n : tree.nodes) inner_binary += n.is_leaf() ? 0 : 1;
  for (std::size_t k = 0; k < wide.nodes.size(); ++k) {
    const auto& w = wide.nodes[k];
    ASSERT_NE(root_of[k], kInvalidId) << "wide node " << k << " has a parent before it";
    std::vector<std::uint32_t> slots;
    float smallest_adopted = kInfinity, largest_inner_slot = 0;
    for (int c2 = 0; c2 < w.count; ++c2) {
      slots.push_back(w.child[c2].bin);
      const BvhNode& b = tree.nodes[w.child[c2].bin];
      EXPECT_EQ(b.is_leaf(), w.child[c2].wide == kInvalidId);
      if (!b.is_leaf()) {
        ASSERT_GT(w.child[c2].wide, k) << "children follow their parents";
        root_of[w.child[c2].wide] = w.child[c2].bin;
        largest_inner_slot = std::max(largest_inner_slot, b.bounds.half_area());
      }
    }
    // Walk the binary subtree from the wide node's root down to its slots.
    std::vector<std::uint32_t> walk = {root_of[k]};
    int adopted = 0, reached = 0;
    while (!walk.empty()) {
      const std::uint32_t b = walk.back();
      walk.pop_back();
      if (std::find(slots.begin(), slots.end(), b) != slots.end() && !(b == root_of[k] && w.count > 1)) {
        ++reached;
        ++seen[b];
        continue;
      }
      ASSERT_FALSE(tree.nodes[b].is_leaf()) << "a binary leaf that is no slot";
      ++adopted;
      if (b != root_of[k]) smallest_adopted = std::min(smallest_adopted, tree.nodes[b].bounds.half_area());
      walk.push_back(tree.nodes[b].first);
      walk.push_back(tree.nodes[b].first + 1);
    }
    EXPECT_EQ(reached, w.count);
    EXPECT_EQ(adopted, w.count - 1);
    EXPECT_LE(largest_inner_slot, smallest_adopted) << "wide node " << k;
  }
  for (std::size_t b = 1; b < tree.nodes.size(); ++b) {
    if (tree.nodes[b].is_leaf()) {
      EXPECT_EQ(seen[b], 1) << "binary leaf " << b;
    }
  }
  // Each wide node adopts up to seven binary inner nodes, and at least one.
  EXPECT_GE(static_cast<double>(wide.nodes.size()), static_cast<double>(inner_binary) / 7);
  EXPECT_LE(wide.nodes.size(), inner_binary);
}

/// SlotOrder::most_prims_first: each wide node holds the same slots as the
/// collapse's order gives it, sorted by the triangles below them, most first
/// (equal counts in the collapse's order).
TEST(WideCollapse, MostPrimsFirstSortsEachNodesSlotsByTriangles) {
  const Scene s = make_random_triangles(20000, 9);
  const FrameData f(s, 0);
  BinaryTree tree;
  build_binned_sah(make_prim_refs(f.view()), BuildConfig{}, tree);
  WideTree<8> plain, sorted;
  collapse_wide(tree, plain);
  collapse_wide(tree, sorted, SlotOrder::most_prims_first);
  ASSERT_EQ(plain.nodes.size(), sorted.nodes.size());
  std::vector<std::uint32_t> below(tree.nodes.size());
  for (std::size_t i = tree.nodes.size(); i-- > 0;) {
    const BvhNode& b = tree.nodes[i];
    below[i] = b.is_leaf() ? b.count : below[b.first] + below[b.first + 1];
  }
  ASSERT_EQ(below[0], 20000u);
  // Wide nodes are numbered in a different order: match them by their slots.
  std::map<std::vector<std::uint32_t>, std::vector<std::uint32_t>> by_set;
  for (const auto& w : plain.nodes) {
    std::vector<std::uint32_t> slots(static_cast<std::size_t>(w.count));
    for (int c = 0; c < w.count; ++c) slots[static_cast<std::size_t>(c)] = w.child[c].bin;
    std::vector<std::uint32_t> key = slots;
    std::sort(key.begin(), key.end());
    std::stable_sort(slots.begin(), slots.end(), [&](auto a, auto b) { return below[a] > below[b]; });
    by_set[key] = slots;
  }
  std::size_t unsorted_before = 0;
  for (const auto& w : plain.nodes) {
    for (int c = 1; c < w.count; ++c) unsorted_before += below[w.child[c - 1].bin] < below[w.child[c].bin];
  }
  EXPECT_GT(unsorted_before, 0u) << "the collapse's own order is already sorted: the test shows nothing";
  for (std::size_t k = 0; k < sorted.nodes.size(); ++k) {
    const auto& w = sorted.nodes[k];
    std::vector<std::uint32_t> slots(static_cast<std::size_t>(w.count));
    for (int c = 0; c < w.count; ++c) {
      slots[static_cast<std::size_t>(c)] = w.child[c].bin;
      if (w.child[c].wide != kInvalidId) {
        ASSERT_GT(w.child[c].wide, k);
        ASSERT_LT(w.child[c].wide, sorted.nodes.size());
      }
    }
    std::vector<std::uint32_t> key = slots;
    std::sort(key.begin(), key.end());
    ASSERT_TRUE(by_set.count(key)) << "wide node " << k << " has slots no node of the plain collapse has";
    EXPECT_EQ(slots, by_set[key]) << "wide node " << k;
  }
}

/// SlotOrder::most_cover_last: each wide node holds the plain collapse's
/// slots, sorted by n * A / a (n triangles of summed area a below a slot
/// whose box has half area A), largest first; a slot over degenerate
/// triangles only comes last. Keys are recomputed here in double precision
/// from the triangles themselves, so neighbours may tie within rounding.
TEST(WideCollapse, MostCoverLastSortsEachNodesSlotsByTestsPerCover) {
  Scene s = make_random_triangles(20000, 11);
  // A few zero-area triangles (all three corners on one point).
  for (std::size_t t = 0; t < 40; ++t) {
    const std::uint32_t v = s.indices[3 * t * 97];
    s.indices[3 * t * 97 + 1] = v;
    s.indices[3 * t * 97 + 2] = v;
  }
  const FrameData f(s, 0);
  std::vector<PrimRef> refs;
  AlignedVector<float> areas;
  make_prim_refs(f.view(), 1, refs, nullptr, &areas);
  ASSERT_EQ(areas.size(), f.view().triangle_count());
  BinaryTree tree;
  build_binned_sah(refs, BuildConfig{}, tree);
  WideTree<8> plain, cover, by_prims;
  collapse_wide(tree, plain);
  collapse_wide(tree, by_prims, SlotOrder::most_prims_first);
  collapse_wide(tree, cover, SlotOrder::most_cover_last, areas);
  EXPECT_THROW(collapse_wide(tree, cover, SlotOrder::most_cover_last), Error) << "no areas given";
  collapse_wide(tree, cover, SlotOrder::most_cover_last, areas);
  ASSERT_EQ(plain.nodes.size(), cover.nodes.size());
  std::vector<double> n(tree.nodes.size()), a(tree.nodes.size());
  for (std::size_t i = tree.nodes.size(); i-- > 0;) {
    const BvhNode& b = tree.nodes[i];
    if (b.is_leaf()) {
      for (std::uint32_t k = 0; k < b.count; ++k) {
        const Triangle t = f.view().triangle(tree.prim_ids[b.first + k]);
        const Vec3 e1f = t.p1 - t.p0, e2f = t.p2 - t.p0;
        const auto d = [](float x) { return static_cast<double>(x); };
        const double e1[3] = {d(e1f.x), d(e1f.y), d(e1f.z)}, e2[3] = {d(e2f.x), d(e2f.y), d(e2f.z)};
        const double cx = e1[1] * e2[2] - e1[2] * e2[1], cy = e1[2] * e2[0] - e1[0] * e2[2],
                     cz = e1[0] * e2[1] - e1[1] * e2[0];
        a[i] += 0.5 * std::sqrt(cx * cx + cy * cy + cz * cz);
      }
      n[i] = b.count;
    } else {
      a[i] = a[b.first] + a[b.first + 1];
      n[i] = n[b.first] + n[b.first + 1];
    }
  }
  auto key = [&](std::uint32_t bin) {
    return a[bin] > 0 ? n[bin] * static_cast<double>(tree.nodes[bin].bounds.half_area()) / a[bin]
                      : std::numeric_limits<double>::infinity();
  };
  std::set<std::vector<std::uint32_t>> plain_sets;
  for (const auto& w : plain.nodes) {
    std::vector<std::uint32_t> slots(static_cast<std::size_t>(w.count));
    for (int c = 0; c < w.count; ++c) slots[static_cast<std::size_t>(c)] = w.child[c].bin;
    std::sort(slots.begin(), slots.end());
    plain_sets.insert(slots);
  }
  std::size_t differs_from_prims = 0;
  std::set<std::vector<std::uint32_t>> prims_orders;
  for (const auto& w : by_prims.nodes) {
    std::vector<std::uint32_t> slots(static_cast<std::size_t>(w.count));
    for (int c = 0; c < w.count; ++c) slots[static_cast<std::size_t>(c)] = w.child[c].bin;
    prims_orders.insert(slots);
  }
  for (std::size_t k = 0; k < cover.nodes.size(); ++k) {
    const auto& w = cover.nodes[k];
    std::vector<std::uint32_t> slots;
    for (int c = 0; c < w.count; ++c) {
      slots.push_back(w.child[c].bin);
      if (c > 0) {
        const double before = key(w.child[c - 1].bin), here = key(w.child[c].bin);
        EXPECT_TRUE(before >= here * (1 - 1e-5)) << "wide node " << k << " slot " << c << ": " << before << " < " << here;
      }
      if (w.child[c].wide != kInvalidId) {
        ASSERT_GT(w.child[c].wide, k);
        ASSERT_LT(w.child[c].wide, cover.nodes.size());
      }
    }
    differs_from_prims += prims_orders.count(slots) == 0;
    std::sort(slots.begin(), slots.end());
    EXPECT_TRUE(plain_sets.count(slots)) << "wide node " << k << " has slots no node of the plain collapse has";
  }
  EXPECT_GT(differs_from_prims, 0u) << "the order is most_prims_first's everywhere: the test shows nothing";
}

/// The sweep of the triangles below each node (sweep_below): on 1, 2 and 3
/// threads, its subtrees on threads once the tree has more than 65,536
/// nodes, each node's count, area and key are those of a plain reverse
/// sweep in the same float operations, to the bit, and the wide trees alike.
TEST(WideCollapse, TheSweepBelowEachNodeIsThePlainReverseSweepOnAnyThreadCount) {
  const Scene s = make_random_triangles(40000, 5);
  const FrameData f(s, 0);
  std::vector<PrimRef> refs;
  AlignedVector<float> areas;
  make_prim_refs(f.view(), 1, refs, nullptr, &areas);
  BuildConfig c;
  c.max_leaf = 1;
  BinaryTree tree;
  build_binned_sah(refs, c, tree);
  ASSERT_GT(tree.nodes.size(), 65536u) << "large enough for the sweep's threads";
  const std::size_t n = tree.nodes.size();
  std::vector<std::uint32_t> prims(n);
  std::vector<float> area(n), key(n);
  for (std::size_t i = n; i-- > 0;) {
    const BvhNode& b = tree.nodes[i];
    float a = 0.0f;
    if (b.is_leaf()) {
      prims[i] = b.count;
      for (std::uint32_t k = 0; k < b.count; ++k) a += areas[tree.prim_ids[b.first + k]];
    } else {
      prims[i] = prims[b.first] + prims[b.first + 1];
      a = area[b.first] + area[b.first + 1];
    }
    area[i] = a;
    key[i] = a > 0.0f ? static_cast<float>(prims[i]) * b.bounds.half_area() / a : std::numeric_limits<float>::infinity();
  }
  WideTree<8> one;
  collapse_wide(tree, one, SlotOrder::most_cover_last, areas, 1);
  for (const unsigned threads : {1u, 2u, 3u}) {
    // Sentinels first (the arrays grow unzeroed, and a fresh block may be
    // the last loop's, holding its values): a node the sweep skips shows.
    WideTree<8> w;
    w.prims.assign(n, kInvalidId);
    w.area.assign(n, std::numeric_limits<float>::quiet_NaN());
    w.key.assign(n, std::numeric_limits<float>::quiet_NaN());
    collapse_wide(tree, w, SlotOrder::most_cover_last, areas, threads);
    ASSERT_EQ(w.prims.size(), n);
    for (std::size_t i = 0; i < n; ++i) {
      ASSERT_EQ(w.prims[i], prims[i]) << "node " << i << ", " << threads << " threads";
      ASSERT_EQ(std::bit_cast<std::uint32_t>(w.area[i]), std::bit_cast<std::uint32_t>(area[i])) << "node " << i;
      ASSERT_EQ(std::bit_cast<std::uint32_t>(w.key[i]), std::bit_cast<std::uint32_t>(key[i])) << "node " << i;
    }
    ASSERT_EQ(w.nodes.size(), one.nodes.size());
    for (std::size_t k = 0; k < w.nodes.size(); ++k) {
      ASSERT_EQ(w.nodes[k].count, one.nodes[k].count);
      for (int c2 = 0; c2 < w.nodes[k].count; ++c2) {
        EXPECT_EQ(w.nodes[k].child[c2].bin, one.nodes[k].child[c2].bin);
        EXPECT_EQ(w.nodes[k].child[c2].wide, one.nodes[k].child[c2].wide);
      }
    }
  }
}

}  // namespace
}  // namespace atracer::test
