// The public C++ API (<atracer/atracer.h>, libatracer.so) as a program sees it:
// only the installed header, against the library's brute force.
#include <gtest/gtest.h>
#include <stdlib.h>

#include <atracer/atracer.h>

#include <algorithm>
#include <filesystem>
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

}  // namespace
