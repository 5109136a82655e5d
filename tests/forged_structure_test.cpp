// Forged saved structures (issue 42): files whose contents were changed and
// whose checksum was then recomputed the way the format does (XXH3-64 of the
// header's first 88 bytes and the body), so only the structures' own checks
// stand between them and a traversal. Triangle ids that are not the build's
// (all 0, not a permutation), leaf and reference counts that are not the
// tree's, and leaves that share packs are each an Error naming the file.
// Boxes, planes, axes and ids forged into files that pass those checks, and
// files built for another mesh, answer as brute force does (the structure is
// refitted on load) or, for the kd-tree, are refused. And Embree: no hit at a
// non-finite t or at t >= tmax, and its errors name the RTCError.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <limits>

#include "atracer/scene/catalog.h"
#include "forged_structure.h"

namespace atracer::test {
namespace {

class Forged : public ::testing::TestWithParam<std::string> {};

TEST_P(Forged, TheLayoutIsReadRightAndAResealedGenuineFileLoads) {
  const Saved s(GetParam(), 301, 5);  // 301: not a multiple of a pack width, so packs hold padding
  const Layout& l = s.layout;
  const std::size_t tail = (l.references_at ? 8 : 0) + (GetParam().starts_with("sbih2") ? 1 : 0);  // after the leaf count
  const std::size_t end = l.leaves_at == 0 ? l.ids_at + 4 * l.ids : l.leaves_at + 8 + tail;
  EXPECT_EQ(end, s.file.size());
  EXPECT_EQ(reseal(s.file), s.file);
  std::size_t real = 0;
  for (std::size_t i = 0; i < l.ids; ++i) real += get<std::uint32_t>(s.file, l.ids_at + 4 * i) != kInvalidId;
  EXPECT_GE(real, 301u);
  EXPECT_NO_THROW(s.load(s.file, "genuine.ats"));
}

/// The tester's file: every id 0. A bvh answered 0 hits where the genuine one gave 15.
TEST_P(Forged, AllTriangleIdsZeroIsAnError) {
  const Saved s(GetParam(), 301, 7);
  std::string forged = s.file;
  for (std::size_t i = 0; i < s.layout.ids; ++i)
    if (get<std::uint32_t>(forged, s.layout.ids_at + 4 * i) != kInvalidId) put<std::uint32_t>(forged, s.layout.ids_at + 4 * i, 0);
  forged = reseal(forged);
  if (GetParam() == "kdtree") {  // a triangle may be in several leaves, but none may be in none (KdTree::check_conservative)
    expect_error([&] { s.load(forged, "forged.ats"); }, {"forged.ats", "corrupt", "triangle 1 is in no leaf"});
    return;
  }
  expect_error([&] { s.load(forged, "forged.ats"); }, {"forged.ats", "corrupt", "not a permutation", "id 0 appears twice"});
}

/// Two ids swapped with a third's value: a triangle twice and one in no leaf.
TEST_P(Forged, ATriangleTwiceIsAnErrorAndOneInNoLeafToo) {
  const Saved s(GetParam(), 301, 9);
  std::size_t at = 0;
  while (get<std::uint32_t>(s.file, s.layout.ids_at + 4 * at) == kInvalidId) ++at;
  const std::uint32_t first = get<std::uint32_t>(s.file, s.layout.ids_at + 4 * at);
  std::size_t other = at + 1;
  while (get<std::uint32_t>(s.file, s.layout.ids_at + 4 * other) == kInvalidId) ++other;
  std::string forged = s.file;
  put<std::uint32_t>(forged, s.layout.ids_at + 4 * other, first);
  forged = reseal(forged);
  if (GetParam() == "kdtree") {
    // A kd-tree legitimately references a triangle twice, but the one replaced
    // is now missing from a leaf whose cell its box overlaps.
    const std::uint32_t lost = get<std::uint32_t>(s.file, s.layout.ids_at + 4 * other);
    ASSERT_NE(lost, first);
    expect_error([&] { s.load(forged, "twice.ats"); }, {"twice.ats", "triangle " + std::to_string(lost) + " "});
    return;
  }
  expect_error([&] { s.load(forged, "twice.ats"); },
               {"twice.ats", "not a permutation", "id " + std::to_string(first) + " appears twice"});
  if (GetParam() == "bvh") return;  // its order has no padding lanes (an id there is out of range)
  // Padding where a triangle was: that triangle is in no leaf.
  forged = s.file;
  const std::uint32_t lost = get<std::uint32_t>(s.file, s.layout.ids_at + 4 * other);
  put<std::uint32_t>(forged, s.layout.ids_at + 4 * other, kInvalidId);
  expect_error([&] { s.load(reseal(forged), "lost.ats"); },
               {"lost.ats", "not a permutation", "triangle " + std::to_string(lost) + " is in no leaf"});
}

/// describe() printed "25 nodes (18446744073709551615 leaves)".
TEST_P(Forged, ALeafCountThatIsNotTheTreesIsAnError) {
  if (GetParam() == "brute") GTEST_SKIP() << "brute force saves no leaf count";
  const Saved s(GetParam(), 301, 11);
  const auto genuine = s.load(s.file, "genuine.ats");
  const std::uint64_t leaves = get<std::uint64_t>(s.file, s.layout.leaves_at);
  EXPECT_NE(genuine->describe().find(std::to_string(leaves) + " leaves"), std::string::npos) << genuine->describe();
  for (const std::uint64_t bad : {std::numeric_limits<std::uint64_t>::max(), leaves + 1, leaves - 1}) {
    std::string forged = s.file;
    put<std::uint64_t>(forged, s.layout.leaves_at, bad);
    expect_error([&] { s.load(reseal(forged), "leaves.ats"); },
                 {"leaves.ats", "corrupt", "the leaf count is " + std::to_string(bad),
                  "holds " + std::to_string(leaves) + " leaves"});
  }
}

/// The tester's forged files loaded and answered wrong. A structure that
/// refits is refitted on load, so it answers as brute force does; the
/// kd-tree (no refit) refuses each.
TEST_P(Forged, ForgedBoxesPlanesAxesIdsAndMeshesAnswerLikeBruteForceOrAreRefused) {
  const Saved s(GetParam(), 301, 21);
  expect_brute_answers(*s.load(s.file, "genuine.ats"), s, "genuine");
  for (const auto& forgery : geometry_forgeries(s)) {
    const std::string& what = forgery.first;
    const std::string& file = forgery.second;
    if (GetParam() == "kdtree") {
      expect_error([&] { s.load(file, "forged.ats"); }, {"forged.ats", "corrupt"});
      continue;
    }
    std::unique_ptr<Accel> a;
    try {
      a = s.load(file, "forged.ats");
    } catch (const Error& e) {
      ADD_FAILURE() << what << ": " << e.what();
      continue;
    }
    expect_brute_answers(*a, s, what);
  }
}

/// What bvh never writes: the header's index-layout flag (sbvh and bvh8 refuse it too).
TEST_P(Forged, AnIndexLayoutFlagOnAStructureThatKeepsCopiesIsAnError) {
  const Saved s(GetParam(), 301, 23);
  auto indexed = make_accel(GetParam());
  BuildConfig config;
  config.leaf_layout = LeafLayout::index;
  indexed->build(s.data.view(), config);
  if (indexed->leaf_layout() == LeafLayout::index) GTEST_SKIP() << "honours the index layout";
  std::string forged = s.file;
  put<std::uint32_t>(forged, 72, get<std::uint32_t>(forged, 72) | 2u);
  expect_error([&] { s.load(reseal(forged), "flag.ats"); }, {"flag.ats", "corrupt", "never keeps"});
}

INSTANTIATE_TEST_SUITE_P(All, Forged, ::testing::ValuesIn(saveable_structures()), structure_param_name);

TEST(ForgedBvh, TheTestersAllZeroFileIsRejectedNotTraced) {
  const Saved s("bvh", 500, 3);
  const std::vector<Ray> rays = conformance_rays(s.data.view(), s.scene.camera, 41);
  const std::size_t genuine = hits(*s.load(s.file, "bvh.ats"), rays);
  EXPECT_GT(genuine, 0u);
  std::string forged = s.file;
  for (std::size_t i = 0; i < s.layout.ids; ++i) put<std::uint32_t>(forged, s.layout.ids_at + 4 * i, 0);
  expect_error([&] { s.load(forged, "bvh.ats"); }, {"checksum"});  // without the reseal
  expect_error([&] { s.load(reseal(forged), "bvh.ats"); }, {"bvh.ats", "triangle ids are not a permutation: id 0 appears twice"});
}

/// Two bvh leaves over the same triangles: the second leaf's range moved onto
/// the first's leaves its own triangles in no leaf.
TEST(ForgedBvh, LeavesThatOverlapOrMissTrianglesAreErrors) {
  const Saved s("bvh", 500, 13);
  std::vector<std::size_t> leaf_at;
  for (std::size_t k = 0; k < s.layout.nodes; ++k) {
    const std::size_t at = kStructureHeaderBytes + 8 + k * 32;
    if (get<std::uint32_t>(s.file, at + 28) != 0) leaf_at.push_back(at);
  }
  ASSERT_GE(leaf_at.size(), 2u);
  std::string forged = s.file;
  put<std::uint32_t>(forged, leaf_at[1] + 24, get<std::uint32_t>(s.file, leaf_at[0] + 24));
  put<std::uint32_t>(forged, leaf_at[1] + 28, 1);
  expect_error([&] { s.load(reseal(forged), "overlap.ats"); }, {"overlap.ats", "in two leaves"});
  // A leaf shortened by one: its last triangle is in no leaf.
  forged = s.file;
  const std::uint32_t count = get<std::uint32_t>(s.file, leaf_at[0] + 28);
  if (count > 1) {
    put<std::uint32_t>(forged, leaf_at[0] + 28, count - 1);
    expect_error([&] { s.load(reseal(forged), "short.ats"); }, {"short.ats", "in no leaf"});
  }
}

TEST(ForgedKdTree, AReferenceCountThatIsNotTheLeavesIsAnError) {
  const Saved s("kdtree", 400, 17);
  const auto genuine = s.load(s.file, "kd.ats");
  const std::uint64_t refs = get<std::uint64_t>(s.file, s.layout.references_at);
  EXPECT_NE(genuine->describe().find(std::to_string(refs) + " references"), std::string::npos) << genuine->describe();
  for (const std::uint64_t bad : {std::numeric_limits<std::uint64_t>::max(), refs + 1, std::uint64_t{0}}) {
    std::string forged = s.file;
    put<std::uint64_t>(forged, s.layout.references_at, bad);
    expect_error([&] { s.load(reseal(forged), "kd.ats"); },
                 {"kd.ats", "the reference count is " + std::to_string(bad), "holds " + std::to_string(refs) + " references"});
  }
  // An id at the triangle count (one past the last) is refused as before.
  std::string forged = s.file;
  put<std::uint32_t>(forged, s.layout.ids_at, 400);
  expect_error([&] { s.load(reseal(forged), "kd.ats"); }, {"kd.ats", "triangle 400 of 400"});
}

/// A kd leaf pointed at another leaf's packs: those packs in two leaves, its own in none.
TEST(ForgedKdTree, LeavesThatSharePacksAreErrors) {
  const Saved s("kdtree", 400, 19);
  std::vector<std::size_t> leaf_at;  // leaves with packs
  for (std::size_t k = 0; k < s.layout.nodes; ++k) {
    const std::size_t at = kStructureHeaderBytes + 8 + k * 8;
    if ((get<std::uint32_t>(s.file, at) & 3u) == 3u && get<std::uint32_t>(s.file, at + 4) != 0) leaf_at.push_back(at);
  }
  ASSERT_GE(leaf_at.size(), 2u);
  std::string forged = s.file;
  put<std::uint64_t>(forged, leaf_at[1], get<std::uint64_t>(s.file, leaf_at[0]));  // word and pack count
  expect_error([&] { s.load(reseal(forged), "share.ats"); }, {"share.ats", "is in two leaves"});
}

/// The kd-tree cannot be refitted on load, so it checks its tree: planes
/// scaled, shifted or NaN, and a triangle left out of a leaf, are refused.
TEST(ForgedKdTree, WrongSplitPlanesAndATriangleLeftOutAreRefused) {
  const Saved s("kdtree", 400, 25);
  auto planes = [&](const char* path, auto&& change) {
    std::string f = s.file;
    for (std::size_t k = 0; k < s.layout.nodes; ++k) {
      const std::size_t at = kStructureHeaderBytes + 8 + k * 8;
      if ((get<std::uint32_t>(f, at) & 3u) != 3u) put<float>(f, at + 4, change(get<float>(f, at + 4)));
    }
    return [f = reseal(f), path, &s] { s.load(f, path); };
  };
  const BBox box = s.data.view().bounds();
  const float shift = 0.05f * box.extent().x;
  expect_error(planes("scaled.ats", [](float v) { return v * 1.5f + 0.1f; }), {"scaled.ats", "corrupt"});
  expect_error(planes("shifted.ats", [&](float v) { return v + shift; }), {"shifted.ats", "corrupt"});
  expect_error(planes("nan.ats", [](float) { return std::numeric_limits<float>::quiet_NaN(); }),
               {"nan.ats", "split plane nan", "outside its cell"});
  expect_error(planes("inf.ats", [](float) { return kInfinity; }), {"inf.ats", "outside its cell"});
  // One reference made padding: that triangle is in no leaf, or missing from one its box overlaps.
  std::size_t at = s.layout.ids_at;
  while (get<std::uint32_t>(s.file, at) == kInvalidId) at += 4;
  const std::uint32_t lost = get<std::uint32_t>(s.file, at);
  std::string forged = s.file;
  put<std::uint32_t>(forged, at, kInvalidId);
  put<std::uint64_t>(forged, s.layout.references_at, get<std::uint64_t>(s.file, s.layout.references_at) - 1);
  expect_error([&] { s.load(reseal(forged), "lost.ats"); }, {"lost.ats", "triangle " + std::to_string(lost) + " "});
  // The scene box shrunk (it sits before the leaf count).
  forged = s.file;
  put<float>(forged, s.layout.leaves_at - sizeof(BBox) + 12, box.center().x);  // hi.x
  expect_error([&] { s.load(reseal(forged), "box.ats"); }, {"box.ats", "scene box"});
}

/// Every genuine kd-tree file passes that check: the builder's own clipping
/// rule, over soups of several sizes and settings, and the bunny.
TEST(ForgedKdTree, GenuineFilesOfEveryKindLoadAndAnswerLikeBruteForce) {
  for (const std::size_t n : {1u, 7u, 300u, 5000u})
    for (const unsigned max_leaf : {1u, 4u, 16u}) {
      SCOPED_TRACE(std::to_string(n) + " triangles, max_leaf " + std::to_string(max_leaf));
      const Scene scene = make_random_triangles(n, 31 + n);
      const FrameData data(scene, 0);
      BuildConfig config;
      config.max_leaf = max_leaf;
      config.bins = max_leaf == 4 ? 32 : 8;
      config.watertight = max_leaf == 16;
      config.leaf_layout = max_leaf == 1 ? LeafLayout::index : LeafLayout::copy;
      auto kd = make_accel("kdtree");
      kd->build(data.view(), config);
      EXPECT_NO_THROW(load_structure(save_structure(*kd, data.view(), config), "kd.ats", data.view()));
    }
  if (!have_shared_scenes()) GTEST_SKIP() << "no shared scenes";
  const Scene bunny = Catalog::builtin().load("bunny", shared_scenes());
  const FrameData data(bunny, 0);
  auto kd = make_accel("kdtree");
  kd->build(data.view(), BuildConfig{});
  EXPECT_NO_THROW(load_structure(save_structure(*kd, data.view(), BuildConfig{}), "bunny.ats", data.view()));
}

// ---------------------------------------------------------------- Embree

#ifdef ATRACER_HAVE_EMBREE
/// One huge triangle (+-1e9, z = 0) seen from 1e12 straight down: a finite hit.
TEST(EmbreeHits, AHugeTriangleFromFarAwayIsAFiniteHit) {
  const Scene scene = scene_from_triangles({{{-1e9f, -1e9f, 0}, {1e9f, -1e9f, 0}, {0, 1e9f, 0}}});
  const FrameData data(scene, 0);
  for (const char* name : {"embree", "embree-low", "embree-high"}) {
    for (const bool watertight : {false, true}) {
      SCOPED_TRACE(std::string(name) + (watertight ? " watertight" : ""));
      auto e = make_accel(name);
      BuildConfig config;
      config.watertight = watertight;
      e->build(data.view(), config);
      Ray r{{0, 0, 1e12f}, 0.0f, {0, 0, -1}, kInfinity};
      Hit h;
      ASSERT_TRUE(e->intersect(r, h));
      EXPECT_TRUE(std::isfinite(h.t));
      EXPECT_NEAR(h.t, 1e12f, 1e6f);
      EXPECT_EQ(h.prim, 0u);
      EXPECT_TRUE(e->occluded(Ray{{0, 0, 1e12f}, 0.0f, {0, 0, -1}, kInfinity}));
      std::vector<Ray> rays(20, Ray{{0, 0, 1e12f}, 0.0f, {0, 0, -1}, kInfinity});
      std::vector<Hit> batch(rays.size());
      e->intersect_batch(rays, batch);
      for (const Hit& b : batch) {
        EXPECT_TRUE(b.valid());
        EXPECT_TRUE(std::isfinite(b.t));
      }
    }
  }
}

/// Embree accepts t <= tfar; every other structure t < tmax. A ray whose
/// tmax is exactly the hit's t misses everywhere (intersect, occluded, batches).
TEST(EmbreeHits, AHitAtExactlyTmaxIsAMissAsInEveryOtherStructure) {
  const Scene scene = scene_from_triangles({{{-1, -1, 0}, {1, -1, 0}, {0, 1, 0}}});
  const FrameData data(scene, 0);
  const Ray at_tmax{{0, 0, 1}, 0.0f, {0, 0, -1}, 1.0f};
  auto brute = make_accel("brute");
  brute->build(data.view(), BuildConfig{});
  Ray rb = at_tmax;
  Hit hb;
  ASSERT_FALSE(brute->intersect(rb, hb));
  for (const char* name : {"embree", "embree-low", "embree-high"}) {
    SCOPED_TRACE(name);
    auto e = make_accel(name);
    e->build(data.view(), BuildConfig{});
    Ray r = at_tmax;
    Hit h;
    EXPECT_FALSE(e->intersect(r, h));
    EXPECT_FALSE(h.valid());
    EXPECT_EQ(h.t, kInfinity);
    EXPECT_FALSE(e->occluded(at_tmax));
    std::vector<Ray> rays(17, at_tmax);  // a whole packet and one ray of the next
    std::vector<Hit> hits(rays.size());
    std::vector<std::uint8_t> occ(rays.size(), 7);
    e->intersect_batch(rays, hits);
    e->occluded_batch(rays, occ);
    for (std::size_t i = 0; i < rays.size(); ++i) {
      EXPECT_FALSE(hits[i].valid()) << i;
      EXPECT_EQ(occ[i], 0) << i;
    }
    // Just past the hit, it is one (t = 1 < tmax), with a finite t.
    Ray past = at_tmax;
    past.tmax = 1.0001f;
    EXPECT_TRUE(e->intersect(past, h));
    EXPECT_TRUE(std::isfinite(h.t));
    EXPECT_TRUE(e->occluded(Ray{{0, 0, 1}, 0.0f, {0, 0, -1}, 1.0001f}));
  }
}

/// Embree's errors say what failed and name the RTCError: here a build over
/// $ATRACER_MEMORY_LIMIT (which the memory monitor enforces), once its
/// geometry buffers fit.
TEST(EmbreeErrors, AnOutOfMemoryBuildSaysSoWithTheErrorCode) {
  const Scene scene = make_random_triangles(20000, 23);
  const FrameData data(scene, 0);
  const char* old = std::getenv("ATRACER_MEMORY_LIMIT");
  const std::string saved = old ? old : "";
  auto build_under = [&](const char* limit) {
    std::string message = "no error";
    ::setenv("ATRACER_MEMORY_LIMIT", limit, 1);
    auto e = make_accel("embree");
    try {
      e->build(data.view(), BuildConfig{});
    } catch (const Error& err) {
      message = err.what();
    }
    if (old) ::setenv("ATRACER_MEMORY_LIMIT", saved.c_str(), 1);
    else ::unsetenv("ATRACER_MEMORY_LIMIT");
    // The failed structure traces nothing, safely, and refuses a refit.
    for (Ray r : conformance_rays(data.view(), scene.camera, 31)) {
      Hit h;
      EXPECT_FALSE(e->intersect(r, h));
    }
    EXPECT_THROW(e->refit(data.view()), Error);
    return message;
  };
  // Below the geometry buffers (60,000 vertices and 20,000 index triples: 0.95 MiB).
  std::string message = build_under("512K");
  EXPECT_NE(message.find("embree: cannot allocate the geometry buffers for 20000 triangles: out of memory "
                         "(RTC_ERROR_OUT_OF_MEMORY; MemAvailable"),
            std::string::npos)
      << message;
  // The buffers fit; the BVH needs more than the rest of 2 MiB.
  message = build_under("2M");
  EXPECT_NE(message.find("embree: the build of 20000 triangles ran out of memory (RTC_ERROR_OUT_OF_MEMORY): it needed more "
                         "than the 2.0 MiB available (MemAvailable, ulimit -v, $ATRACER_MEMORY_LIMIT)"),
            std::string::npos)
      << message;
  // And without the limit the same build succeeds and traces.
  auto e = make_accel("embree");
  e->build(data.view(), BuildConfig{});
  EXPECT_GT(hits(*e, conformance_rays(data.view(), scene.camera, 29)), 0u);
}
#endif

}  // namespace
}  // namespace atracer::test
