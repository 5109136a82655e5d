// The public C++ API (<atracer/atracer.h>, libatracer.so) as a program sees it:
// only the installed header, against the library's brute force.
#include <gtest/gtest.h>
#include <stdlib.h>
#include <sys/resource.h>
#include <unistd.h>

#include <atracer/atracer.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>

namespace {

struct Soup {
  std::vector<atracer::Vec3> vertices;
  std::vector<atracer::Index3> triangles;
};

Soup soup(std::size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> unit(0.0f, 1.0f), small(-0.05f, 0.05f);
  Soup s;
  for (std::size_t t = 0; t < n; ++t) {
    const atracer::Vec3 c{unit(rng), unit(rng), unit(rng)};
    for (int k = 0; k < 3; ++k) s.vertices.push_back(c + atracer::Vec3{small(rng), small(rng), small(rng)});
    const auto b = static_cast<std::uint32_t>(3 * t);
    s.triangles.push_back({b, b + 1, b + 2});
  }
  return s;
}

std::vector<atracer::Ray> rays(std::size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> pos(-0.5f, 1.5f), dir(-1.0f, 1.0f);
  std::vector<atracer::Ray> out;
  for (std::size_t i = 0; i < n; ++i) {
    const atracer::Vec3 o{pos(rng), pos(rng), pos(rng)};
    const atracer::Vec3 target{0.5f + 0.3f * dir(rng), 0.5f + 0.3f * dir(rng), 0.5f + 0.3f * dir(rng)};
    out.push_back({o, 0.0f, target - o});
  }
  return out;
}

void expect_error(const std::function<void()>& fn, const std::string& fragment) {
  try {
    fn();
    ADD_FAILURE() << "no error; expected one with '" << fragment << "'";
  } catch (const atracer::Error& e) {
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
  }
}

TEST(Api, EveryStructureAgreesWithBruteForceSingleAndBatch) {
  const Soup s = soup(800, 1);
  const std::vector<atracer::Ray> rs = rays(2000, 2);
  const atracer::Structure brute("brute", s.vertices, s.triangles);
  std::vector<atracer::Ray> ref_rays = rs;
  std::vector<atracer::Hit> ref(rs.size());
  brute.intersect(ref_rays, ref, 1);
  std::size_t hits = 0;
  for (const auto& h : ref) hits += h.valid();
  ASSERT_GT(hits, rs.size() / 5);
  for (const std::string& name : atracer::structures()) {
    if (name.rfind("embree", 0) == 0) continue;  // its own triangle test: checked with a tolerance elsewhere
    SCOPED_TRACE(name);
    const atracer::Structure st(name, s.vertices, s.triangles, atracer::BuildConfig{.bins = 12, .max_leaf = 4, .threads = 2});
    EXPECT_EQ(st.name(), name);
    EXPECT_EQ(st.triangle_count(), 800u);
    EXPECT_EQ(st.config().threads, 2u);
    std::vector<atracer::Ray> batch = rs;
    std::vector<atracer::Hit> got(rs.size());
    st.intersect(batch, got);
    std::vector<std::uint8_t> occ(rs.size());
    st.occluded(rs, occ);
    for (std::size_t i = 0; i < rs.size(); ++i) {
      ASSERT_EQ(got[i].valid(), ref[i].valid()) << i;
      EXPECT_EQ(got[i].t, ref[i].t) << i;
      EXPECT_EQ(occ[i] != 0, ref[i].valid()) << i;
      atracer::Ray one = rs[i];
      atracer::Hit h;
      EXPECT_EQ(st.intersect(one, h), ref[i].valid());
      EXPECT_EQ(h.t, ref[i].t);
      EXPECT_EQ(st.occluded(rs[i]), ref[i].valid());
    }
  }
}

TEST(Api, RefitSaveAndLoad) {
  Soup s = soup(500, 3);
  const std::vector<atracer::Ray> rs = rays(1000, 4);
  atracer::Structure st("sbih2", s.vertices, s.triangles);
  for (auto& v : s.vertices) v = v * 1.1f;
  st.refit(s.vertices);
  const atracer::Structure fresh("brute", s.vertices, s.triangles);
  // A private folder (mkdtemp): a fixed name in /tmp could be a planted link.
  std::string dir = (std::filesystem::temp_directory_path() / "atracer-api-test.XXXXXX").string();
  ASSERT_NE(mkdtemp(dir.data()), nullptr);
  const std::string file = dir + "/structure.ats";
  st.save(file);
  const atracer::Structure loaded = atracer::Structure::load(file, s.vertices, s.triangles, 1);
  std::filesystem::remove_all(dir);
  for (const atracer::Ray& r : rs) {
    atracer::Ray a = r, b = r, c = r;
    atracer::Hit ha, hb, hc;
    st.intersect(a, ha);
    fresh.intersect(b, hb);
    loaded.intersect(c, hc);
    EXPECT_EQ(ha.t, hb.t);
    EXPECT_EQ(ha.t, hc.t);
    EXPECT_EQ(ha.prim, hc.prim);
  }
  EXPECT_EQ(loaded.memory().total(), st.memory().total());
}

TEST(Api, BadArgumentsAreErrors) {
  const Soup s = soup(10, 5);
  expect_error([&] { atracer::Structure("octree", s.vertices, s.triangles); }, "unknown structure");
  std::vector<atracer::Index3> bad = s.triangles;
  bad[3][1] = 30;
  expect_error([&] { atracer::Structure("bvh", s.vertices, bad); }, "triangle 3 has vertex index 30, but there are 30 vertices");
  std::vector<atracer::Vec3> nan = s.vertices;
  nan[7].y = std::numeric_limits<float>::quiet_NaN();
  expect_error([&] { atracer::Structure("bvh", nan, s.triangles); }, "vertex 7 is not finite");
  std::vector<atracer::Vec3> huge = s.vertices;
  huge[9].z = -1e19f;
  expect_error([&] { atracer::Structure("bvh", huge, s.triangles); }, "vertex 9 lies beyond +-1e10");
  huge[9].z = -1.0001e10f;  // just past the accepted range (README, "Coordinate range")
  expect_error([&] { atracer::Structure("bvh", huge, s.triangles); }, "vertex 9 lies beyond +-1e10");
  expect_error([&] { atracer::Structure("bvh", s.vertices, s.triangles, atracer::BuildConfig{.bins = 1}); }, "bins");
  atracer::Structure st("bvh", s.vertices, s.triangles);
  expect_error([&] { st.refit(std::vector<atracer::Vec3>(3)); }, "refit needs 30 vertices");
  std::vector<atracer::Ray> r(4);
  std::vector<atracer::Hit> h(3);
  expect_error([&] { st.intersect(r, h); }, "4 rays but room for 3 hits");
  expect_error([&] { atracer::Structure::load("/nonexistent/x.ats", s.vertices, s.triangles); }, "x.ats");
  // A ray that cannot be traced is an error naming what is wrong, never a silent miss.
  atracer::Ray zero{{0, 0, 0}, 0.0f, {0, 0, 0}};
  atracer::Hit miss;
  expect_error([&] { st.intersect(zero, miss); }, "ray: the direction is zero");
  expect_error([&] { (void)st.occluded(zero); }, "ray: the direction is zero");
  // A negative tmin used to make a ray that hits at t = 5 a silent miss (and a shadow ray unoccluded).
  const std::vector<atracer::Vec3> quad = {{-1, -1, 0}, {1, -1, 0}, {1, 1, 0}, {-1, 1, 0}};
  const std::vector<atracer::Index3> two = {{0, 1, 2}, {0, 2, 3}};
  const atracer::Structure q("bvh8", quad, two);
  atracer::Ray down{{0.1f, 0.2f, 5}, -1e-30f, {0, 0, -1}};
  expect_error([&] { q.intersect(down, miss); }, "ray: tmin is negative");
  expect_error([&] { (void)q.occluded(down); }, "ray: tmin is negative");
  std::vector<atracer::Ray> batch(3, down);
  batch[0].tmin = batch[2].tmin = 0;
  std::vector<atracer::Hit> hits(3);
  expect_error([&] { q.intersect(batch, hits); }, "ray 1: tmin is negative");
  std::vector<std::uint8_t> occ(3);
  expect_error([&] { q.occluded(batch, occ); }, "ray 1: tmin is negative");
  down.tmin = 0;
  EXPECT_TRUE(q.occluded(down));
  ASSERT_TRUE(q.intersect(down, miss));
  EXPECT_FLOAT_EQ(miss.t, 5.0f);
  expect_error([] { atracer::load_mesh("marbles", 1000000); }, "does not exist");
  EXPECT_GT(atracer::load_mesh("marbles").triangles.size(), 100u);
  EXPECT_EQ(atracer::version(), ATRACER_VERSION_STRING);
}

/// A moved-from Structure used to segfault in every method.
TEST(Api, AMovedFromStructureIsAnErrorInEveryMethod) {
  const Soup s = soup(50, 6);
  atracer::Structure a("bvh", s.vertices, s.triangles);
  atracer::Structure b = std::move(a);
  atracer::Ray r{{0.5f, 0.5f, -2}, 0.0f, {0, 0, 1}};
  atracer::Hit h;
  std::vector<atracer::Ray> rs(3, r);
  std::vector<atracer::Hit> hs(3);
  std::vector<std::uint8_t> occ(3);
  const std::string moved = "this Structure was moved from";
  auto all_throw = [&](atracer::Structure& x) {
    expect_error([&] { x.intersect(r, h); }, moved);
    expect_error([&] { (void)x.occluded(r); }, moved);
    expect_error([&] { x.intersect(rs, hs); }, moved);
    expect_error([&] { x.occluded(rs, occ); }, moved);
    expect_error([&] { x.refit(s.vertices); }, moved);
    expect_error([&] { x.save("/nonexistent/x.ats"); }, moved);
    expect_error([&] { (void)x.name(); }, moved);
    expect_error([&] { (void)x.describe(); }, moved);
    expect_error([&] { (void)x.memory(); }, moved);
    expect_error([&] { (void)x.node_count(); }, moved);
    expect_error([&] { (void)x.vertex_count(); }, moved);
    expect_error([&] { (void)x.triangle_count(); }, moved);
    expect_error([&] { (void)x.config(); }, moved);
  };
  all_throw(a);
  EXPECT_EQ(b.name(), "bvh");
  atracer::Structure c("brute", s.vertices, s.triangles);
  c = std::move(b);
  all_throw(b);
  EXPECT_EQ(c.triangle_count(), 50u);
  a = std::move(c);  // a moved-from Structure takes a new one
  EXPECT_EQ(a.name(), "bvh");
}

/// threads = 100000 started ~32k threads, threw and left them running.
TEST(Api, ThreadCountsAboveTheLimitAndUnknownEnumsAreErrors) {
  const Soup s = soup(20, 7);
  const std::string limit = std::to_string(atracer::kMaxThreads);
  EXPECT_EQ(atracer::kMaxThreads, 1024u);
  expect_error([&] { atracer::Structure("bvh", s.vertices, s.triangles, {.threads = 100000}); }, "100000 threads is more than " + limit);
  expect_error([] { atracer::BuildConfig{.threads = 100000}.validate(); }, "[1, " + limit + "] (kMaxThreads), got 100000");
  expect_error([&] { atracer::Structure("sbih2", s.vertices, s.triangles, {.threads = atracer::kMaxThreads + 1}); }, limit);
  const atracer::Structure st("bvh", s.vertices, s.triangles);
  std::vector<atracer::Ray> rs = rays(3000, 8);
  std::vector<atracer::Hit> hs(rs.size());
  std::vector<std::uint8_t> occ(rs.size());
  expect_error([&] { st.intersect(rs, hs, 100000); }, "intersect: 100000 threads is more than " + limit);
  expect_error([&] { st.occluded(rs, occ, atracer::kMaxThreads + 1); }, "more than " + limit);
  expect_error([&] { atracer::Structure::load("/nonexistent/x.ats", s.vertices, s.triangles, 100000); }, "load: 100000 threads");
  st.intersect(rs, hs, 3);  // and a sane count still works
  // Enum values that are none of the enum's.
  expect_error([&] { atracer::Structure("sbih", s.vertices, s.triangles, {.split = atracer::FourWaySplit(77)}); },
               "unknown split rule 77");
  expect_error([&] { atracer::Structure("bih", s.vertices, s.triangles, {.leaf_layout = atracer::LeafLayout(77)}); },
               "unknown leaf layout 77");
  atracer::BuildConfig ok;
  ok.split = atracer::FourWaySplit::binary;
  ok.leaf_layout = atracer::LeafLayout::index;
  ok.threads = atracer::kMaxThreads;
  EXPECT_NO_THROW(ok.validate());
}

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
constexpr bool kSanitized = true;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer) || __has_feature(memory_sanitizer)
constexpr bool kSanitized = true;
#else
constexpr bool kSanitized = false;
#endif
#else
constexpr bool kSanitized = false;
#endif

std::size_t thread_count() {
  std::size_t n = 0;
  for ([[maybe_unused]] const auto& e : std::filesystem::directory_iterator("/proc/self/task")) ++n;
  return n;
}

/// Run by ThreadsThatCannotStartAreStoppedBeforeTheError in a process of its
/// own: under an address-space limit with room for a few thread stacks only,
/// a batch on 64 threads fails, and every thread it started is gone.
TEST(Api, AnAnimationUpdatesLikeTheCommandLineAndAnswersLikeAFreshStructure) {
  // Flattened, the animation traces the very triangles of load_mesh's frames.
  atracer::Animation a("marbles", "bvh8", "2", 1.3, "0:4", "", "", {}, "cost", /*flatten=*/true);
  EXPECT_FALSE(a.two_level());
  ASSERT_EQ(a.frame_count(), 5u);
  EXPECT_FALSE(a.has_frame());
  std::vector<atracer::Ray> r(1);
  std::vector<atracer::Hit> h(1);
  expect_error([&] { a.intersect(r, h); }, "not been updated");
  const std::vector<std::string> reasons = {"start", "", "period", "", "period"};
  for (std::size_t f = 0; f < 5; ++f) {
    const atracer::UpdateInfo u = a.update(f);
    EXPECT_EQ(u.reason, reasons[f]) << f;
    EXPECT_EQ(u.rebuilt, f % 2 == 0) << f;
    EXPECT_GT(u.sah_cost, 1.0);
    const atracer::Mesh m = atracer::load_mesh("marbles", f);
    const atracer::Structure s("bvh8", m.vertices, m.triangles);
    if (u.rebuilt) {
      EXPECT_DOUBLE_EQ(s.sah_cost(), u.sah_cost) << "a build is a fresh structure's tree";
    }
    std::vector<atracer::Ray> ra = rays(300, static_cast<unsigned>(f)), rb = ra;
    std::vector<atracer::Hit> ha(ra.size()), hb(rb.size());
    a.intersect(ra, ha);
    s.intersect(rb, hb);
    for (std::size_t i = 0; i < ra.size(); ++i) {
      EXPECT_EQ(ha[i].prim, hb[i].prim) << f << " " << i;
      EXPECT_EQ(ha[i].t, hb[i].t) << f << " " << i;
    }
  }
  EXPECT_EQ(a.update(1).reason, "gap") << "a step back builds";
  expect_error([&] { a.update(5); }, "does not exist");
  expect_error([] { atracer::Animation("marbles", "bvh", "sometimes"); }, "sometimes");
  EXPECT_EQ(a.render(8, 6).size(), 48u);
}


// Two levels (the marbles' instances, the default): every frame's hits are
// the flattened scene's up to the rounding of the instances' transforms, and
// each names its instance: 0 the floor and box (10 triangles), k the marble
// k - 1 (the sphere's triangles each, in order).
TEST(Api, ATwoLevelAnimationAnswersLikeTheFlattenedSceneAndNamesEachHitsInstance) {
  atracer::Animation a("marbles", "bvh8", "auto", 1.3, "0:3");
  EXPECT_TRUE(a.two_level());
  std::size_t compared = 0, other = 0;
  for (std::size_t f = 0; f < 4; ++f) {
    a.update(f);
    const atracer::Mesh m = atracer::load_mesh("marbles", f);
    const atracer::Structure s("brute", m.vertices, m.triangles);
    const std::size_t sphere = (m.triangles.size() - 10) / 48;
    std::vector<atracer::Ray> ra = rays(400, static_cast<unsigned>(f)), rb = ra;
    std::vector<atracer::Hit> ha(ra.size()), hb(rb.size());
    a.intersect(ra, ha);
    s.intersect(rb, hb);
    for (std::size_t i = 0; i < ra.size(); ++i) {
      ++compared;
      if (ha[i].prim != hb[i].prim) {
        ++other;
        continue;
      }
      if (ha[i].prim == atracer::kInvalidId) {
        EXPECT_EQ(a.instance_of(ha[i].prim), atracer::kInvalidId);
        continue;
      }
      EXPECT_NEAR(ha[i].t, hb[i].t, 1e-4f * hb[i].t) << f << " " << i;
      const std::uint32_t want = ha[i].prim < 10 ? 0u : static_cast<std::uint32_t>(1 + (ha[i].prim - 10) / sphere);
      EXPECT_EQ(a.instance_of(ha[i].prim), want) << f << " " << i;
    }
  }
  EXPECT_LE(other, compared / 200) << other << " of " << compared << " rays hit another triangle than the flattened scene";
}

TEST(ApiThreads, DISABLED_ChildUnderAnAddressSpaceLimit) {
  const Soup s = soup(100, 9);
  const atracer::Structure st("bvh", s.vertices, s.triangles, {.threads = 1});
  std::vector<atracer::Ray> rs = rays(3000, 10);
  std::vector<atracer::Hit> hs(rs.size());
  std::string line;
  std::size_t vm_kib = 0;
  for (std::ifstream status("/proc/self/status"); std::getline(status, line);)
    if (line.rfind("VmSize:", 0) == 0) vm_kib = std::stoul(line.substr(7));
  ASSERT_GT(vm_kib, 0u);
  const std::size_t before = thread_count();
  const rlim_t room = (vm_kib + 64 * 1024) * 1024;  // 64 MiB: a few 8 MiB stacks
  const rlimit limit{room, room};
  ASSERT_EQ(setrlimit(RLIMIT_AS, &limit), 0);
  expect_error([&] { st.intersect(rs, hs, 64); }, "cannot start 64 threads");
  EXPECT_EQ(thread_count(), before) << "threads the failed batch started are still running";
  st.intersect(rs, hs, 2);  // the pool still works
}

TEST(ApiThreads, ThreadsThatCannotStartAreStoppedBeforeTheError) {
  if (kSanitized) GTEST_SKIP() << "a sanitizer's shadow memory needs more address space than the limit leaves";
  const std::string self = std::filesystem::read_symlink("/proc/self/exe").string();
  FILE* child = popen(("'" + self + "' --gtest_also_run_disabled_tests --gtest_filter=ApiThreads.DISABLED_Child* 2>&1").c_str(), "r");
  ASSERT_NE(child, nullptr);
  std::string out;
  char buf[4096];
  while (std::size_t n = fread(buf, 1, sizeof buf, child)) out.append(buf, n);
  EXPECT_EQ(pclose(child), 0) << out;
  EXPECT_NE(out.find("[  PASSED  ] 1 test"), std::string::npos) << out;
}

}  // namespace
