// BVH invariants: references, nesting, leaf sizes, node counts and memory,
// before and after refit.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "atracer/accel/bvh/bvh.h"
#include "atracer/accel/bvh/sah_bins.h"
#include "atracer/accel/common/packed_triangles.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/scene/procedural.h"
#include "atracer/util/error.h"
#include "test_util.h"

namespace atracer {
namespace {

void check_invariants(const Bvh& bvh, const SceneView& view, const BuildConfig& config) {
  const BinaryTree& t = bvh.tree();
  const std::size_t n = view.triangle_count();
  ASSERT_FALSE(t.nodes.empty());
  std::vector<int> referenced(n, 0);
  std::size_t leaves = 0;
  for (std::size_t k = 0; k < t.nodes.size(); ++k) {
    const BvhNode& node = t.nodes[k];
    if (node.is_leaf()) {
      ++leaves;
      EXPECT_LE(node.count, config.max_leaf);
      for (std::uint32_t i = node.first; i < node.first + node.count; ++i) {
        const std::uint32_t id = t.prim_ids[i];
        ASSERT_LT(id, n);
        referenced[id]++;
        EXPECT_TRUE(node.bounds.contains(view.triangle(id).bounds())) << "leaf " << k << " misses triangle " << id;
      }
    } else {
      ASSERT_GT(node.first, k) << "children follow their parent";
      ASSERT_LT(node.first + 1, t.nodes.size());
      EXPECT_TRUE(node.bounds.contains(t.nodes[node.first].bounds)) << "node " << k;
      EXPECT_TRUE(node.bounds.contains(t.nodes[node.first + 1].bounds)) << "node " << k;
    }
  }
  for (std::size_t i = 0; i < n; ++i) EXPECT_EQ(referenced[i], 1) << "triangle " << i;
  EXPECT_EQ(leaves, t.leaves);
  EXPECT_EQ(t.nodes.size(), 2 * leaves - 1);
  const MemoryStats m = bvh.memory();
  EXPECT_EQ(m.node_bytes, t.nodes.size() * 32);
  EXPECT_EQ(m.ref_bytes, n * 4);
  EXPECT_EQ(m.triangle_bytes, n * sizeof(Triangle));
  EXPECT_EQ(reinterpret_cast<std::uintptr_t>(t.nodes.data()) % 32, 0u) << "node array is 32-byte aligned";
}

// Binning places a triangle at the centre of its conservative box (as
// Embree's builders do), not at its vertex mean: on a long thin triangle the
// two lie far apart.
TEST(PrimRefs, TheCentroidIsTheCentreOfTheConservativeBox) {
  const std::vector<Triangle> tris{{{0, 0, 0}, {10, 0, 0}, {0, 0.1f, 0}}, {{-3, 2, 1}, {-2, 2, 1}, {-3, 7, 5}}};
  const Scene scene = test::scene_from_triangles(tris, "thin");
  const FrameData f(scene, 0);
  const std::vector<PrimRef> refs = make_prim_refs(f.view());
  ASSERT_EQ(refs.size(), tris.size());
  for (std::size_t i = 0; i < tris.size(); ++i) {
    EXPECT_EQ(refs[i].bounds, conservative_bounds(tris[i])) << i;
    EXPECT_EQ(refs[i].centroid, refs[i].bounds.center()) << i;
    EXPECT_GT(length(refs[i].centroid - tris[i].centroid()), 0.5f) << i << ": the test needs a box centre away from the vertex mean";
  }
}

// The parallel refit's leaf list belongs to the tree it was made for: after a
// rebuild over an empty scene (whose refit makes no new list), a refit on two
// threads must not walk the old tree's leaves.
TEST(Bvh, RefitOnTwoThreadsAfterARebuildOverAnEmptySceneTouchesNoOldLeaf) {
  const Scene big = make_random_triangles(20000, 4);
  const FrameData f(big, 0);
  BuildConfig c;
  c.threads = 2;
  Bvh bvh;
  bvh.build(f.view(), c);
  bvh.refit(f.view());  // makes the leaf list: thousands of leaves, so the parallel path
  ASSERT_GT(bvh.tree().leaves, 1024u);  // more than two of its 512-leaf chunks
  Scene empty = make_random_triangles(1, 3);
  empty.indices.clear();
  empty.material_ids.clear();
  const FrameData e(empty, 0);
  bvh.build(e.view(), c);
  bvh.refit(e.view());
  EXPECT_TRUE(bvh.tree().nodes.empty());
  Ray r{{0, 0, -5}, 0.0f, {0, 0, 1}, kInfinity};
  Hit h;
  EXPECT_FALSE(bvh.intersect(r, h, nullptr));
}

// The packs grow unzeroed (UninitVector). A build that stops between
// add_leaf_later() and fill_later() (a check or an allocation that throws)
// must not leave its packs holding what the memory held, here the last
// build's triangles: the next refit finds them padding.
TEST(PackedTriangles, ARefitAfterABuildThatStoppedBeforeItsFillFindsPaddingNotStaleTriangles) {
  const Scene s = make_random_triangles(64, 9);
  const FrameData f(s, 0);
  std::vector<std::uint32_t> ids(16);
  for (std::uint32_t i = 0; i < 16; ++i) ids[i] = i + 3;
  PackedTriangles<8> packs;
  for (const bool indexed : {false, true}) {
    packs.clear(false, indexed);
    packs.reserve(16, 1);
    packs.add_leaf_later(ids.data(), 16);
    packs.fill_later(f.view(), 1);
    ASSERT_EQ(packs.id(1, 7), 18u);
    packs.clear(false, indexed);  // the next build: room for the same leaf, never filled
    packs.add_leaf_later(ids.data(), 16);
    packs.refit(f.view(), 1);
    for (std::size_t k = 0; k < 2; ++k)
      for (int l = 0; l < 8; ++l) EXPECT_EQ(packs.id(k, l), kInvalidId) << "pack " << k << " lane " << l << (indexed ? ", indexed" : "");
  }
}

TEST(Bvh, NodeIs32Bytes) { EXPECT_EQ(sizeof(BvhNode), 32u); }

TEST(Bvh, InvariantsHoldForSeveralSettings) {
  const Scene s = make_random_triangles(5000, 3);
  const FrameData f(s, 0);
  for (unsigned bins : {2u, 8u, 64u})
    for (unsigned mlt : {1u, 4u, 16u, 64u}) {
      BuildConfig c;
      c.bins = bins;
      c.max_leaf = mlt;
      Bvh bvh;
      bvh.build(f.view(), c);
      SCOPED_TRACE("bins " + std::to_string(bins) + " mlt " + std::to_string(mlt));
      check_invariants(bvh, f.view(), c);
    }
}

TEST(Bvh, MaxLeafOneGivesSingleTriangleLeaves) {
  const Scene s = make_random_triangles(1000, 4);
  const FrameData f(s, 0);
  BuildConfig c;
  c.max_leaf = 1;
  Bvh bvh;
  bvh.build(f.view(), c);
  EXPECT_EQ(bvh.tree().leaves, 1000u);
}

TEST(Bvh, MoreBinsGiveALowerSahCost) {
  const Scene s = make_random_triangles(20000, 5);
  const FrameData f(s, 0);
  BuildConfig few, many;
  few.bins = 2;
  many.bins = 32;
  Bvh a, b;
  a.build(f.view(), few);
  b.build(f.view(), many);
  EXPECT_LT(sah_cost(b.tree(), many), sah_cost(a.tree(), few)) << "32 bins must beat 2 bins on SAH cost";
}

TEST(Bvh, RefitKeepsInvariantsThroughAnAnimation) {
  MarblesParams p;
  p.marbles = 20;
  p.frames = 30;
  const Scene s = make_marbles(p);
  FrameData f(s, 0);
  Bvh bvh;
  const BuildConfig c;
  bvh.build(f.view(), c);
  const std::size_t nodes = bvh.node_count();
  for (std::size_t k = 1; k < s.frame_count(); ++k) {
    f.load(s, k);
    bvh.refit(f.view());
    EXPECT_EQ(bvh.node_count(), nodes) << "refit changes no topology";
  }
  check_invariants(bvh, f.view(), c);
}

TEST(Bvh, RefitRejectsAnotherTopology) {
  const Scene a = make_random_triangles(100, 1), b = make_random_triangles(200, 1);
  Bvh bvh;
  bvh.build(FrameData(a, 0).view(), BuildConfig{});
  EXPECT_THROW(bvh.refit(FrameData(b, 0).view()), Error);
}

TEST(Bvh, IdenticalTrianglesBuildInBoundedDepth) {
  std::vector<Triangle> t(100000, Triangle{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}});
  const Scene s = test::scene_from_triangles(t);
  Bvh bvh;
  bvh.build(FrameData(s, 0).view(), BuildConfig{});
  EXPECT_LE(bvh.tree().depth, 20u) << "coincident centroids split at the median";
  check_invariants(bvh, FrameData(s, 0).view(), BuildConfig{});
}

/// References below each node of a binary tree (leaves' counts summed up).
std::vector<std::uint32_t> subtree_counts(const BinaryTree& t) {
  std::vector<std::uint32_t> n(t.nodes.size(), 0);
  for (std::size_t k = t.nodes.size(); k-- > 0;)
    n[k] = t.nodes[k].is_leaf() ? t.nodes[k].count : n[t.nodes[k].first] + n[t.nodes[k].first + 1];
  return n;
}

/// SAH cost with counts in packs of w (the quantity LeafRule{w} minimises).
double packed_sah(const BinaryTree& t, unsigned w) {
  const double root = static_cast<double>(t.nodes[0].bounds.half_area());
  double c = 0;
  for (const BvhNode& n : t.nodes) {
    const std::uint32_t packs = (n.count + w - 1) / w;  // whole packs
    c += static_cast<double>(n.bounds.half_area()) / root * (n.is_leaf() ? static_cast<double>(packs) : 1.0);
  }
  return c;
}

TEST(BinnedSah, ThesisLeafRuleSplitsEveryNodeAboveMltAndNoOther) {
  const Scene s = make_random_triangles(5000, 11);
  BuildConfig c;
  c.max_leaf = 8;
  BinaryTree t;
  build_binned_sah(make_prim_refs(FrameData(s, 0).view()), c, t);
  const auto n = subtree_counts(t);
  for (std::size_t k = 0; k < t.nodes.size(); ++k) {
    EXPECT_EQ(t.nodes[k].is_leaf(), n[k] <= c.max_leaf) << "node " << k;
  }
}

/// SAH termination (LeafRule{8}) on groups of 6 coincident triangles (one
/// pack each) 10 units apart: a node of two groups (12 <= mlt) costs two
/// packs as a leaf and about 1.2 split, so it is split and every leaf is one
/// group, which no split can divide; the thesis rule keeps such pairs as
/// leaves. Leaves stay within mlt, and the SAH cost in packs is the lower.
TEST(BinnedSah, SahLeafTerminationSplitsOnlyWhereItPays) {
  std::vector<Triangle> tris;
  for (int row = 0; row < 10; ++row)
    for (int col = 0; col < 20; ++col) {
      const float x = 10.0f * static_cast<float>(col), y = 10.0f * static_cast<float>(row);
      for (int i = 0; i < 6; ++i) tris.push_back({{x, y, 0}, {x + 1, y, 0}, {x, y + 1, 0}});
    }
  const Scene s = test::scene_from_triangles(tris);
  const std::vector<PrimRef> refs = make_prim_refs(FrameData(s, 0).view());
  BuildConfig c;
  c.max_leaf = 16;
  BinaryTree sah, thesis;
  build_binned_sah(refs, c, sah, nullptr, LeafRule{8});
  build_binned_sah(refs, c, thesis);
  const auto n = subtree_counts(sah);
  std::size_t split_small = 0;
  for (std::size_t k = 0; k < sah.nodes.size(); ++k) {
    if (sah.nodes[k].is_leaf()) {
      EXPECT_LE(sah.nodes[k].count, c.max_leaf);
      const BBox& b = sah.nodes[k].bounds;
      EXPECT_EQ(sah.nodes[k].count, 6u) << "leaf " << k << ": one group";
      EXPECT_LT(b.hi.x - b.lo.x, 5.0f) << "leaf " << k;
      EXPECT_LT(b.hi.y - b.lo.y, 5.0f) << "leaf " << k;
    } else if (n[k] <= c.max_leaf) {
      ++split_small;
    }
  }
  EXPECT_GT(split_small, 0u) << "some nodes within mlt are split";
  EXPECT_LT(packed_sah(sah, 8), packed_sah(thesis, 8));
}

TEST(BinnedSah, TheSideTestSendsLeftExactlyTheBinsUpToTheSplit) {
  // SideTest decides on one axis in scalars what the Binner's vector bins
  // say: left exactly where the reference's bin is at most the split's, for
  // centres inside, on and past the bin planes, NaN, infinities and a huge
  // scale (a tiny extent).
  using sah::Binner;
  using sah::Box4;
  using sah::f4;
  using sah::SideTest;
  std::mt19937 rng(46);
  std::uniform_real_distribution<float> u(-2.0f, 3.0f);
  const float inf = std::numeric_limits<float>::infinity(), nan = std::numeric_limits<float>::quiet_NaN();
  for (const float extent : {1.0f, 1e-30f, 7.5f}) {
    Box4 cb;
    cb.extend(f4(simd::vfloat<4>::native{0.0f, -1.0f, 0.25f, 0.0f}));
    cb.extend(f4(simd::vfloat<4>::native{extent, -1.0f + extent, 0.25f + extent, 0.0f}));
    for (const unsigned nb : {8u, 13u, 32u}) {
      const Binner binner(cb, nb);
      for (int axis = 0; axis < 3; ++axis)
        for (unsigned split = 0; split + 1 < nb; ++split) {
          const SideTest left_of(binner, axis, split);
          std::vector<float> coords{nan, inf, -inf, 0.0f, extent, -1.0f, 0.25f};
          for (unsigned b = 0; b <= nb; ++b) coords.push_back(cb.lo[axis] + extent * static_cast<float>(b) / static_cast<float>(nb));
          for (int i = 0; i < 200; ++i) coords.push_back(cb.lo[axis] + extent * u(rng));
          for (const float c : coords) {
            BuildRef r;
            BBox box{{0.5f, 0.5f, 0.5f}, {0.5f, 0.5f, 0.5f}};
            box.lo[static_cast<std::size_t>(axis)] = c;
            box.hi[static_cast<std::size_t>(axis)] = c;
            r.set(box, 9);
            const bool bins_left = binner(sah::centre(r))[axis] <= static_cast<int>(split);
            ASSERT_EQ(left_of(r), bins_left) << "axis " << axis << ", " << nb << " bins, split " << split << ", centre " << c;
          }
        }
    }
  }
}

TEST(Bvh, RejectsBadBuildConfig) {
  const Scene s = make_random_triangles(10, 1);
  Bvh bvh;
  BuildConfig c;
  c.bins = 1;
  EXPECT_THROW(bvh.build(FrameData(s, 0).view(), c), Error);
  c = {};
  c.max_leaf = 0;
  EXPECT_THROW(bvh.build(FrameData(s, 0).view(), c), Error);
}

}  // namespace
}  // namespace atracer
