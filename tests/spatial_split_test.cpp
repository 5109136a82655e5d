// --quality high (issue 46): the split BVH's clipping, its trees (spatial
// splits taken, within the budget, the same for any thread count) and bvh,
// bvh8 and sbvh built from it against brute force on generated and real
// scenes, every path: single rays, batches, watertight, refit, loaded from a
// saved file. (A two-level scene's static meshes by default:
// aff_instances_test.cpp.)
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <set>

#include "atracer/accel/bvh/spatial_bins.h"
#include "atracer/accel/bvh/spatial_sah.h"
#include "atracer/accel/bvh8/bvh8.h"
#include "atracer/accel/common/parallel_build.h"
#include "atracer/accel/common/wide_collapse.h"
#include "atracer/accel/serialize.h"
#include "atracer/scene/catalog.h"
#include "atracer/scene/procedural.h"
#include "atracer/util/rng.h"
#include "conformance.h"
#include "test_util.h"

namespace atracer::test {
namespace {

BuildConfig high(unsigned threads = 1) {
  BuildConfig c;
  c.quality = BuildQuality::high;
  c.threads = threads;
  return c;
}

TEST(SpatialSplit, SplitBoundsHoldEachSidesPartWithinTheBox) {
  Rng rng(461);
  for (int i = 0; i < 2000; ++i) {
    const Triangle t{{rng.uniform(-4, 4), rng.uniform(-4, 4), rng.uniform(-4, 4)},
                     {rng.uniform(-4, 4), rng.uniform(-4, 4), rng.uniform(-4, 4)},
                     {rng.uniform(-4, 4), rng.uniform(-4, 4), rng.uniform(-4, 4)}};
    BBox box;
    box.extend(Vec3{rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-3, 3)});
    box.extend(Vec3{rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-3, 3)});
    const int axis = static_cast<int>(rng.below(3));
    const auto ax = static_cast<std::size_t>(axis);
    const float pos = rng.uniform(box.lo[ax], box.hi[ax]);
    BBox left, right;
    split_bounds(t, box, axis, pos, left, right);
    for (const BBox* b : {&left, &right}) {
      if (b->empty()) continue;
      for (std::size_t a = 0; a < 3; ++a) {
        EXPECT_GE(b->lo[a], box.lo[a]);
        EXPECT_LE(b->hi[a], box.hi[a]);
      }
    }
    if (!left.empty()) {
      EXPECT_LE(left.hi[ax], pos);
    }
    if (!right.empty()) {
      EXPECT_GE(right.lo[ax], pos);
    }
    for (int k = 0; k < 200; ++k) {
      float u = rng.uniform(0, 1), v = rng.uniform(0, 1);
      if (u + v > 1) { u = 1 - u; v = 1 - v; }
      const Vec3 p = t.p0 + (t.p1 - t.p0) * u + (t.p2 - t.p0) * v;
      if (p.x < box.lo.x || p.x > box.hi.x || p.y < box.lo.y || p.y > box.hi.y || p.z < box.lo.z || p.z > box.hi.z) continue;
      const BBox& side = p[ax] <= pos ? left : right;
      ASSERT_FALSE(side.empty()) << "triangle " << i << " has a point on that side";
      for (std::size_t a = 0; a < 3; ++a) {
        ASSERT_GE(p[a], side.lo[a]) << "triangle " << i << " point " << k;
        ASSERT_LE(p[a], side.hi[a]) << "triangle " << i << " point " << k;
      }
    }
  }
}

/// Long thin triangles across a field of small ones: what spatial splits are for.
Scene slivers(std::uint64_t seed, int small = 3000, int slivers = 300) {
  Rng rng(seed);
  std::vector<Triangle> tris;
  for (int i = 0; i < small; ++i) {
    const Vec3 c{rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(-10, 10)};
    tris.push_back({c, c + Vec3{0.2f, 0, 0}, c + Vec3{0, 0.2f, 0.1f}});
  }
  for (int i = 0; i < slivers; ++i) {
    const Vec3 a{rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(-10, 10)};
    const Vec3 b{rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(-10, 10)};
    tris.push_back({a, b, b + Vec3{0, 0.3f, 0.2f}});
  }
  Scene s = scene_from_triangles(tris, "slivers");
  s.camera.eye = {0, 0, 30};
  s.camera.look_at = {0, 0, 0};
  return s;
}

// The spatial binning's cheapest cut against the same SAH summed by brute
// force: at every plane, each triangle's box if it lies on one side, else
// the box of its part on either side (split_bounds, which clips exactly and
// pads a few ulps), and the counts by the bins of its box's ends.
/// n random triangles in the unit cube, the first n / 4 spanning most of it.
std::vector<Triangle> random_triangles(std::size_t n, std::uint64_t seed) {
  Rng rng(seed);
  std::vector<Triangle> tris;
  for (std::size_t i = 0; i < n; ++i) {
    const Vec3 c{rng.uniform(), rng.uniform(), rng.uniform()};
    const float s = i < n / 4 ? 1.0f : rng.uniform(0.0f, 0.6f);
    auto corner = [&] {
      const float x = rng.uniform(), y = rng.uniform(), z = rng.uniform();
      return c + Vec3{s * (x - 0.5f), s * (y - 0.5f), s * (z - 0.5f)};
    };
    const Vec3 a = corner(), b = corner();
    tris.push_back({a, b, corner()});
  }
  return tris;
}

/// Each triangle's reference (its conservative box), and their box.
std::vector<sah::Ref> whole_refs(const std::vector<Triangle>& tris, sah::Box4& bounds) {
  std::vector<sah::Ref> refs(tris.size());
  for (std::size_t i = 0; i < tris.size(); ++i) {
    refs[i].set(conservative_bounds(tris[i]), static_cast<std::uint32_t>(i));
    bounds.extend(refs[i].lo, refs[i].hi);
  }
  return refs;
}

TEST(SpatialSplit, TheSpatialBinsWeighEachCutByTheTrianglesPartsOnEitherSide) {
  const std::vector<Triangle> tris = random_triangles(24, 46);
  sah::Box4 bounds;
  const std::vector<sah::Ref> refs = whole_refs(tris, bounds);
  BuildConfig config;
  const sah::SpatialSplit got = sah::best_spatial(tris, refs, bounds, config, 0);
  ASSERT_GE(got.axis, 0);
  float want = kInfinity;
  const BBox box = bounds.bbox();
  for (int a = 0; a < 3; ++a) {
    const float lo = box.lo[a], width = (box.hi[a] - lo) / static_cast<float>(kSpatialBins), inv_width = 1.0f / width;
    auto bin_of = [&](float x) {
      return std::clamp(std::floor((x - lo) * inv_width), 0.0f, static_cast<float>(kSpatialBins - 1));
    };
    for (unsigned k = 0; k + 1 < kSpatialBins; ++k) {
      const float plane = lo + static_cast<float>(k + 1) * width;
      BBox left, right;
      float n_left = 0, n_right = 0;
      for (std::size_t i = 0; i < tris.size(); ++i) {
        const BBox b = sah::Box4{refs[i].lo, refs[i].hi}.bbox();
        const float b0 = bin_of(b.lo[a]), b1 = bin_of(b.hi[a]);
        if (b0 <= static_cast<float>(k)) ++n_left;
        if (b1 > static_cast<float>(k)) ++n_right;
        if (b1 <= static_cast<float>(k)) {
          left.extend(b);
        } else if (b0 > static_cast<float>(k)) {
          right.extend(b);
        } else {
          BBox l, r;
          split_bounds(tris[i], b, a, plane, l, r);
          if (!l.empty()) left.extend(l);
          if (!r.empty()) right.extend(r);
        }
      }
      if (n_left == 0 || n_right == 0) continue;
      want = std::min(want, 1.0f + (left.half_area() * n_left + right.half_area() * n_right) / box.half_area());
    }
  }
  EXPECT_NEAR(got.cost, want, 1e-4f * want) << "axis " << got.axis << " bin " << got.bin;
}

// More than kBuildChunk references bin in chunks on the threads given: the
// same cut, to the bit, as one thread's pass.
TEST(SpatialSplit, TheChunkedSpatialBinningFindsOneThreadsCut) {
  const std::vector<Triangle> tris = random_triangles(kBuildChunk + kBuildChunk / 2, 47);
  sah::Box4 bounds;
  const std::vector<sah::Ref> refs = whole_refs(tris, bounds);
  BuildConfig config;
  const sah::SpatialSplit one = sah::best_spatial(tris, refs, bounds, config, 8, 1);
  ASSERT_GE(one.axis, 0);
  for (const unsigned threads : {2u, 3u}) {
    const sah::SpatialSplit many = sah::best_spatial(tris, refs, bounds, config, 8, threads);
    EXPECT_EQ(many.axis, one.axis) << threads;
    EXPECT_EQ(many.bin, one.bin) << threads;
    EXPECT_EQ(many.cost, one.cost) << threads;
    EXPECT_EQ(many.plane, one.plane) << threads;
  }
}

TEST(SpatialSplit, SplitsLargeTrianglesWithinTheBudgetAndBindsEveryPart) {
  const std::vector<Triangle> tris = scene_triangles(slivers(7));
  BinaryTree tree;
  build_spatial_sah(tris, high(), tree, LeafRule{8});
  const std::size_t n = tris.size();
  EXPECT_GT(tree.prim_ids.size(), n + n / 50) << "spatial splits must add references on slivers";
  EXPECT_LE(tree.prim_ids.size(), n + static_cast<std::size_t>(kSpatialBudget * static_cast<float>(n)));
  std::set<std::uint32_t> seen(tree.prim_ids.begin(), tree.prim_ids.end());
  EXPECT_EQ(seen.size(), n) << "every triangle in some leaf";
  // Every inner node's box holds its children's.
  for (const BvhNode& node : tree.nodes) {
    if (node.is_leaf()) continue;
    for (const std::uint32_t c : {node.first, node.first + 1}) {
      const BBox& b = tree.nodes[c].bounds;
      for (std::size_t a = 0; a < 3; ++a) {
        EXPECT_GE(b.lo[a], node.bounds.lo[a]);
        EXPECT_LE(b.hi[a], node.bounds.hi[a]);
      }
    }
  }
}

// Stich et al.'s overlap test: a node looks for a spatial split only where
// its object split's children overlap by more than kSpatialAlpha of the
// root's half area. The slivers alone split spatially; the same slivers
// with two specks far out (a root box 10^4 times as wide, so that every
// overlap among the slivers is about 1e-8 of its area) take none. (It
// checks the test, not alpha's value: any alpha above about 1e-8 passes.)
TEST(SpatialSplit, TriesSpatialSplitsOnlyWhereTheOverlapIsAFractionOfTheRoots) {
  std::vector<Triangle> tris = scene_triangles(slivers(7));
  BinaryTree tree;
  build_spatial_sah(tris, high(), tree, LeafRule{8});
  const std::size_t n = tris.size();
  EXPECT_GT(tree.prim_ids.size(), n + n / 50) << "spatial splits on the slivers alone";
  for (const float x : {-1e5f, 1e5f}) tris.push_back({Vec3{x, x, x}, Vec3{x + 0.1f, x, x}, Vec3{x, x + 0.1f, x}});
  build_spatial_sah(tris, high(), tree, LeafRule{8});
  EXPECT_EQ(tree.prim_ids.size(), tris.size()) << "overlaps below kSpatialAlpha of the root's area: no spatial split";
}

/// The structures that build from the split BVH.
const char* const kHigh[] = {"bvh", "bvh8", "sbvh"};

void expect_conforms(const Scene& scene, bool watertight = false) {
  const FrameData f(scene, 0);
  BuildConfig c = high();
  c.watertight = watertight;
  const std::vector<Ray> rays = conformance_rays(f.view(), scene.camera, 47);
  const Reference ref = brute_reference(f.view(), rays, watertight);
  for (const char* name : kHigh) {
    auto a = make_accel(name);
    build_structure(*a, f.view(), c);
    EXPECT_EQ(a->tree_quality(), BuildQuality::high) << name;
    EXPECT_EQ(compare_with_reference(*a, f.view(), rays, ref), "") << name << " " << scene.name;
    // Loaded from its saved form, it answers the same (and says it has spatial splits).
    const std::string bytes = save_structure(*a, f.view(), c);
    const std::unique_ptr<Accel> b = load_structure(bytes, "saved", f.view());
    EXPECT_EQ(b->tree_quality(), BuildQuality::high) << name;
    EXPECT_EQ(compare_with_reference(*b, f.view(), rays, ref), "") << name << " " << scene.name << " loaded";
  }
}

TEST(SpatialSplit, ConformsOnGeneratedScenes) {
  expect_conforms(slivers(9));
  expect_conforms(slivers(10), true);
  expect_conforms(make_random_triangles(sanitized_scale(4000, 4), 12));
}

TEST(SpatialSplit, ConformsOnRealScenes) {
  ATRACER_REQUIRE_SHARED_SCENES();
  // The kitchen too where the tests run at full speed (not under the sanitizers).
  std::vector<std::string> names{"sponza"};
  if (sanitized_scale(2, 2) == 2) names.emplace_back("kitchen");
  for (const std::string& name : names) expect_conforms(Catalog::builtin().load(name, shared_scenes()));
}

TEST(SpatialSplit, RefitsToAnotherFrameAndConforms) {
  const Scene scene = make_explode(slivers(13), 3, 3);
  const FrameData f0(scene, 0), f2(scene, 2);
  const std::vector<Ray> rays = conformance_rays(f2.view(), scene.camera, 48);
  const Reference ref = brute_reference(f2.view(), rays);
  for (const char* name : kHigh) {
    auto a = make_accel(name);
    build_structure(*a, f0.view(), high(2));
    a->refit(f2.view());
    EXPECT_EQ(compare_with_reference(*a, f2.view(), rays, ref), "") << name;
  }
}

// Large enough for nodes to be tasks of their own (more than kSubtreeRefs
// references: the root and the levels below it), which the threads share.
TEST(SpatialSplit, BuildsTheSameTreeOnOneTwoAndThreeThreads) {
  const Scene scene = slivers(11, 18000, 1800);
  ASSERT_GT(scene.triangle_count(), 4 * std::size_t{kSubtreeRefs});
  const FrameData f(scene, 0);
  for (const char* name : kHigh) {
    std::string first;
    for (const unsigned threads : {1u, 2u, 3u}) {
      auto a = make_accel(name);
      build_structure(*a, f.view(), high(threads));
      const std::string bytes = save_structure(*a, f.view(), high(threads));
      if (threads == 1) first = bytes;
      else EXPECT_TRUE(bytes == first) << name << " " << threads << " threads";
    }
  }
}

// Medium is what it was; auto, given to one structure, is medium (a soup is rebuilt or refitted every frame).
// bvh8's high build charges a node Bvh8::kHighTraversalCost of the
// caller's K_T (its 8-wide node test is cheaper than a pack of 8 triangle
// tests): its wide nodes are those of the split BVH built with that K_T,
// not the caller's.
TEST(SpatialSplit, Bvh8HighBuildsChargeANodeLessThanTheCallersKT) {
  const Scene scene = slivers(9);
  const FrameData f(scene, 0);
  const std::vector<Triangle> tris = scene_triangles(scene);
  auto wide_nodes = [&](float k_t) {
    BuildConfig c = high();
    c.bins = std::max(c.bins, Bvh8::kMinBins);
    c.cost_traversal = k_t;
    BinaryTree tree;
    build_spatial_sah(tris, c, tree, LeafRule{8});
    WideTree<8> wide;
    collapse_wide(tree, wide);
    return wide.nodes.size();
  };
  const std::size_t scaled = wide_nodes(Bvh8::kHighTraversalCost), full = wide_nodes(1.0f);
  ASSERT_NE(scaled, full) << "the scene must tell the two costs apart";
  Bvh8 a;
  a.build(f.view(), high());
  EXPECT_EQ(a.node_count(), scaled);
}

TEST(SpatialSplit, MediumAndAutoBuildObjectSplitsAlone) {
  const Scene scene = slivers(14);
  const FrameData f(scene, 0);
  for (const char* name : kHigh) {
    BuildConfig medium, automatic;
    medium.quality = BuildQuality::medium;
    automatic.quality = BuildQuality::automatic;
    auto a = make_accel(name), b = make_accel(name), h = make_accel(name);
    build_structure(*a, f.view(), medium);
    build_structure(*b, f.view(), automatic);
    build_structure(*h, f.view(), high());
    EXPECT_EQ(a->tree_quality(), BuildQuality::medium) << name;
    EXPECT_EQ(b->tree_quality(), BuildQuality::medium) << name;
    EXPECT_TRUE(save_structure(*a, f.view(), medium) == save_structure(*b, f.view(), automatic)) << name;
    EXPECT_LT(h->sah_cost(), a->sah_cost()) << name << ": spatial splits must lower the SAH cost on slivers";
    // A refit after a high build keeps its references (a triangle in two leaves) and its quality.
    h->refit(f.view());
    EXPECT_EQ(h->tree_quality(), BuildQuality::high) << name;
  }
}

}  // namespace
}  // namespace atracer::test
