// The accepted coordinate range (README, "Coordinate range"): vertices within
// +-1e10 and a scene at least 1e-9 across, rays within +-1e12 with a
// direction whose largest component is at least 1e-3. At both ends every
// structure, in both triangle-test modes, answers as the exact geometry says;
// just outside, loading and the API refuse with a clear error. Before the
// range was narrowed, a triangle at +-1e14 hit from above was missed by every
// structure (a float product of three lengths overflowed), and a 1e-14 mesh
// gave t off by 2e-4 (subnormal products).
#include <cmath>

#include "atracer/accel/accel.h"
#include "test_util.h"

namespace atracer {
namespace {

using test::expect_error;

struct Case {
  const char* what;
  float size;  ///< The triangle spans [-size, size] in x and y at z = 0.
  Vec3 org, dir;
  double t;  ///< The exact hit distance in units of |dir|.
};

/// Every structure, both modes, on one triangle: the hit's t within a relative 1e-5 of the exact one.
void expect_exact_hits(const Case& c) {
  const std::vector<Vec3> pos = {{-c.size, -c.size, 0}, {c.size, -c.size, 0}, {0, c.size, 0}};
  const std::vector<std::uint32_t> idx = {0, 1, 2};
  ASSERT_EQ(positions_out_of_range(pos), "") << c.what;
  const SceneView view{pos, idx};
  const Ray ray{c.org, 0.0f, c.dir, kInfinity};
  ASSERT_TRUE(ray_is_traceable(ray)) << c.what;
  for (const bool watertight : {false, true})
    for (const std::string& name : accel_names()) {
      auto a = make_accel(name);
      BuildConfig config;
      config.threads = 1;
      config.watertight = watertight;
      build_structure(*a, view, config);
      Ray r = ray;
      Hit h;
      const std::string tag = std::string(c.what) + " " + name + (watertight ? " watertight" : "");
      ASSERT_TRUE(a->intersect(r, h)) << tag;
      EXPECT_EQ(h.prim, 0u) << tag;
      EXPECT_TRUE(std::isfinite(h.t)) << tag;
      EXPECT_NEAR(static_cast<double>(h.t), c.t, 1e-5 * c.t) << tag;
      EXPECT_TRUE(a->occluded(ray)) << tag;
    }
}

TEST(CoordinateRange, TheLargeEndIsAnsweredExactly) {
  // The largest triangle, from the farthest origin, straight down.
  expect_exact_hits({"1e10 from 1e12", 1e10f, {1e9f, -2e9f, 1e12f}, {0, 0, -1}, 1e12});
  // ... along the shortest accepted direction: t of 1e15.
  expect_exact_hits({"1e10 from 1e12, |dir| 1e-3", 1e10f, {1e9f, -2e9f, 1e12f}, {0, 0, -1e-3f}, 1e15});
  // ... along the longest: direction components of 1e12, from a far corner, t = 1.
  expect_exact_hits({"1e10, dir 1e12", 1e10f, {-1e12f, 1e12f, 1e12f}, {1e12f, -1e12f, -1e12f}, 1.0});
}

TEST(CoordinateRange, TheSmallEndIsAnsweredExactly) {
  // A scene 1e-9 across, seen from as near as its own size and from 1 unit away.
  expect_exact_hits({"1e-9 near", 5e-10f, {1e-11f, -2e-11f, 1e-9f}, {0, 0, -1}, 1e-9});
  expect_exact_hits({"1e-9 far", 5e-10f, {1e-11f, -2e-11f, 1.0f}, {0, 0, -1}, 1.0});
  expect_exact_hits({"1e-9 near, |dir| 1e-3", 5e-10f, {1e-11f, -2e-11f, 1e-9f}, {0, 0, -1e-3f}, 1e-6});
}

TEST(CoordinateRange, JustOutsideIsRefusedWithAClearError) {
  EXPECT_NE(positions_out_of_range(std::vector<Vec3>{{0, 0, 0}, {1.0001e10f, 0, 0}}).find("vertex 1 lies beyond +-1e10"),
            std::string::npos);
  EXPECT_EQ(positions_out_of_range(std::vector<Vec3>{{0, 0, 0}, {1e10f, 0, -1e10f}}), "");
  EXPECT_NE(positions_out_of_range(std::vector<Vec3>{{0, 0, 0}, {5e-10f, 0, 0}}).find("the scene is only 5e-10 across"),
            std::string::npos);
  EXPECT_EQ(positions_out_of_range(std::vector<Vec3>{{1, 1, 1}, {1, 1, 1}}), "");  // a single point: every triangle misses
  Ray r{{0, 0, 1.0001e12f}, 0.0f, {0, 0, -1}, kInfinity};
  EXPECT_STREQ(ray_untraceable_reason(r), "an origin coordinate lies beyond +-1e12");
  r.org.z = 1e12f;
  EXPECT_EQ(ray_untraceable_reason(r), nullptr);
  r.dir = {0, 9.99e-4f, 0};
  EXPECT_NE(std::string(ray_untraceable_reason(r)).find("shorter than 1e-3"), std::string::npos);
  r.dir = {0, 0, -1.0001e12f};
  EXPECT_STREQ(ray_untraceable_reason(r), "a direction component lies beyond +-1e12");
  // A loaded scene is checked frame by frame, naming the frame.
  Scene s;
  s.name = "test";
  s.vertex_count = 3;
  s.indices = {0, 1, 2};
  s.frames = std::make_shared<StoredFrames>(std::vector<std::vector<Vec3>>{{{0, 0, 0}, {2e-10f, 0, 0}, {0, 2e-10f, 0}}});
  expect_error([&] { FrameData f(s, 0); }, {"test", "frame 0: the scene is only 2e-10 across"});
}

}  // namespace
}  // namespace atracer
