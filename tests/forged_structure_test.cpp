// Forged saved structures (issue 42): files whose contents were changed and
// whose checksum was then recomputed the way the format does (XXH3-64 of the
// header's first 88 bytes and the body), so only the structures' own checks
// stand between them and a traversal. Triangle ids that are not the build's
// (all 0, not a permutation), leaf and reference counts that are not the
// tree's, and leaves that share packs are each an Error naming the file.
// And Embree: no hit at a non-finite t or at t >= tmax, and its errors name
// the RTCError.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>

#include <xxhash.h>

#include "atracer/accel/serialize.h"
#include "atracer/scene/procedural.h"
#include "conformance.h"
#include "test_util.h"

namespace atracer::test {
namespace {

/// The checksum recomputed after a forgery, as save_structure computes it.
std::string reseal(std::string file) {
  XXH3_state_t* state = XXH3_createState();
  XXH3_64bits_reset(state);
  XXH3_64bits_update(state, file.data(), kStructureHeaderBytes - 8);
  XXH3_64bits_update(state, file.data() + kStructureHeaderBytes, file.size() - kStructureHeaderBytes);
  const std::uint64_t h = XXH3_64bits_digest(state);
  XXH3_freeState(state);
  std::memcpy(file.data() + kStructureHeaderBytes - 8, &h, sizeof h);
  return file;
}

template <class T>
T get(const std::string& s, std::size_t at) {
  T v;
  std::memcpy(&v, s.data() + at, sizeof v);
  return v;
}
template <class T>
void put(std::string& s, std::size_t at, T v) {
  std::memcpy(s.data() + at, &v, sizeof v);
}

/// Where a saved structure's fields lie in the file (offsets from its start;
/// the layouts of Bvh::save, PackedTree::save_tree and BruteForce::save).
struct Layout {
  std::size_t nodes = 0, node_bytes = 0;  ///< Node count, bytes per node (first node at kStructureHeaderBytes + 8).
  std::size_t ids_at = 0, ids = 0;        ///< The first triangle id, the id count.
  std::size_t leaves_at = 0;              ///< The saved leaf count (0: none, brute).
  std::size_t references_at = 0;          ///< The kd-tree's reference count (0: none).
};

Layout layout_of(const Accel& accel, const std::string& file) {
  const std::string name = accel.name();
  Layout l;
  std::size_t at = kStructureHeaderBytes;
  if (name != "brute") {
    l.nodes = get<std::uint64_t>(file, at);
    EXPECT_EQ(l.nodes, accel.node_count());
    l.node_bytes = accel.memory().node_bytes / std::max<std::size_t>(1, accel.node_count());
    at += 8 + l.nodes * l.node_bytes;
  }
  if (name != "bvh") at += 1;  // PackedTriangles' layout flag
  l.ids = get<std::uint64_t>(file, at);
  l.ids_at = at + 8;
  at = l.ids_at + 4 * l.ids;
  if (name == "brute") return l;
  if (name != "bvh" && name != "sbvh" && name != "bvh8") at += sizeof(BBox);
  l.leaves_at = at;
  if (name == "kdtree") l.references_at = at + 8;
  return l;
}

struct Saved {
  Scene scene;
  FrameData data;
  std::string file;
  Layout layout;
  Saved(const std::string& name, std::size_t triangles, std::uint64_t seed)
      : scene(make_random_triangles(triangles, seed)), data(scene, 0) {
    auto accel = make_accel(name);
    accel->build(data.view(), BuildConfig{});
    file = save_structure(*accel, data.view(), BuildConfig{});
    layout = layout_of(*accel, file);
  }
  std::unique_ptr<Accel> load(const std::string& forged, const std::string& path) const {
    return load_structure(forged, path, data.view());
  }
};

std::vector<std::string> saveable_structures() {
  std::vector<std::string> out;
  for (const auto& n : accel_names())
    if (make_accel(n)->supports_save()) out.push_back(n);
  return out;
}

std::size_t hits(const Accel& a, const std::vector<Ray>& rays) {
  std::size_t n = 0;
  for (Ray r : rays) {
    Hit h;
    n += a.intersect(r, h) ? 1 : 0;
  }
  return n;
}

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
  if (GetParam() == "kdtree") {
    // A kd-tree may reference a triangle in several leaves: ids < the triangle
    // count and a consistent reference count are what it can check.
    EXPECT_NO_THROW(s.load(forged, "forged.ats"));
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
  if (GetParam() == "kdtree") {  // a kd-tree legitimately references a triangle twice
    EXPECT_NO_THROW(s.load(forged, "twice.ats"));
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
