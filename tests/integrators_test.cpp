// Integrators: reflection and refraction against the analytic optics, AO on a
// plane and in a corner, the path tracer's furnace test, and images that do
// not depend on the thread count.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "atracer/accel/accel.h"
#include "atracer/render/integrators.h"
#include "atracer/scene/procedural.h"
#include "test_util.h"

namespace atracer::test {
namespace {

constexpr float kPi = std::numbers::pi_v<float>;

TEST(Optics, ReflectionMirrorsAboutTheNormal) {
  const Vec3 r = reflect(normalize(Vec3{1, -1, 0}), {0, 1, 0});
  EXPECT_NEAR(r.x, std::sqrt(0.5f), 1e-6f);
  EXPECT_NEAR(r.y, std::sqrt(0.5f), 1e-6f);
}

TEST(Optics, RefractionFollowsSnellAndReflectsTotallyBeyondTheCriticalAngle) {
  const Vec3 n{0, 1, 0};
  for (float deg = 0; deg < 89; deg += 7) {
    const float th = deg * kPi / 180;
    const Vec3 d{std::sin(th), -std::cos(th), 0};
    Vec3 t;
    ASSERT_TRUE(refract(d, n, 1.0f / 1.5f, t)) << deg;  // air into glass
    const float sin_t = t.x / length(t);
    EXPECT_NEAR(1.0f * std::sin(th), 1.5f * sin_t, 1e-5f) << "Snell at " << deg << " degrees";
    EXPECT_NEAR(length(t), 1.0f, 1e-5f);
    EXPECT_LT(t.y, 0) << "continues through the surface";
  }
  // Glass into air: critical angle asin(1 / 1.5) = 41.81 degrees.
  const float critical = std::asin(1.0f / 1.5f);
  Vec3 t;
  EXPECT_TRUE(refract({std::sin(critical - 0.01f), -std::cos(critical - 0.01f), 0}, n, 1.5f, t));
  EXPECT_FALSE(refract({std::sin(critical + 0.01f), -std::cos(critical + 0.01f), 0}, n, 1.5f, t)) << "total internal reflection";
  EXPECT_EQ(fresnel_dielectric(std::cos(critical + 0.01f), 1.5f, 1.0f), 1.0f);
  // Normal incidence: ((n1 - n2) / (n1 + n2))^2 = 0.04; grazing: 1.
  EXPECT_NEAR(fresnel_dielectric(1.0f, 1.0f, 1.5f), 0.04f, 1e-6f);
  EXPECT_NEAR(fresnel_dielectric(1e-4f, 1.0f, 1.5f), 1.0f, 1e-3f);
}

TEST(Optics, MirrorSphereReflectsRaysAsTheAnalyticSphereDoes) {
  // A finely tessellated mirror sphere; for camera rays that hit it, the
  // Whitted reflection direction (about the hit facet's normal) must match the
  // reflection about the analytic normal (p - c) / r to within the facets' angular error.
  Material mirror;
  mirror.specular = {1, 1, 1};
  const Scene s = make_sphere({0, 0, 0}, 1.0f, 64, mirror);
  const FrameData f(s, 0);
  auto accel = make_accel("sbvh");
  accel->build(f.view(), BuildConfig{});
  Rng rng(3);
  int tested = 0;
  for (int i = 0; i < 2000; ++i) {
    const Vec3 o{rng.uniform(-0.9f, 0.9f), rng.uniform(-0.9f, 0.9f), 5};
    Ray r{o, 0, {0, 0, -1}, kInfinity};
    Hit h;
    if (!accel->intersect(r, h)) continue;
    const Vec3 p = r.org + r.dir * h.t;
    Vec3 n = geometric_normal(f.view(), h.prim);
    if (dot(n, r.dir) > 0) n = -n;
    const Vec3 analytic = reflect(r.dir, normalize(p));
    const Vec3 traced = reflect(r.dir, n);
    // 64 rings: facet normals within about pi / 64 of the true normal; reflection doubles it.
    EXPECT_GT(dot(analytic, traced), std::cos(2.0f * kPi / 64.0f)) << "ray " << i;
    ++tested;
  }
  EXPECT_GT(tested, 1000);
}

/// A context over `s` with a freshly built BVH (kept alive by the caller's unique_ptr).
struct Ctx {
  std::unique_ptr<Accel> accel;
  FrameData frame;
  RenderContext ctx;
  explicit Ctx(const Scene& s)
      : accel(make_accel("bvh")), frame(s, 0), ctx((accel->build(frame.view(), BuildConfig{}), *accel), s, frame.view(), s.camera) {}
};

TEST(Whitted, AMirrorShowsWhatTheReflectedRaySees) {
  // A mirror floor at y = 0 and a red wall at z = -5 (facing +z); the camera
  // ray hits the floor at (0, 0, -2) from (0, 2, 0): the reflection goes to (0, 2, -4) ... the wall.
  Scene s = scene_from_triangles({{{-10, 0, -10}, {10, 0, 10}, {10, 0, -10}}, {{-10, 0, -10}, {-10, 0, 10}, {10, 0, 10}},
                                  {{-10, -10, -5}, {10, -10, -5}, {10, 10, -5}}, {{-10, -10, -5}, {10, 10, -5}, {-10, 10, -5}}});
  Material mirror, red;
  mirror.specular = {1, 1, 1};
  mirror.diffuse = {0, 0, 0};
  red.diffuse = {1, 0, 0};
  s.materials = {mirror, red};
  s.material_ids = {0, 0, 1, 1};
  s.light.position = {0, 5, 5};
  const Ctx c(s);
  const WhittedIntegrator whitted(IntegratorSettings{});
  Rng rng(1);
  const Vec3 L = whitted.radiance(c.ctx, {{0, 2, 0}, 0, {0, -1, -1}, kInfinity}, rng, nullptr);
  EXPECT_GT(L.x, 0.1f) << "red from the wall";
  EXPECT_NEAR(L.y, 0.0f, 1e-6f);
  EXPECT_NEAR(L.z, 0.0f, 1e-6f);
  // Depth 0: no reflection, only the (black) mirror's own shading.
  IntegratorSettings flat;
  flat.max_depth = 0;
  EXPECT_NEAR(WhittedIntegrator(flat).radiance(c.ctx, {{0, 2, 0}, 0, {0, -1, -1}, kInfinity}, rng, nullptr).x, 0.0f, 1e-6f);
}

TEST(Sampling, CosineHemisphereHasTheCosineDensity) {
  // For the density cos(theta) / pi, cos^2(theta) is uniform on [0, 1) and the
  // azimuth uniform on [0, 2 pi). 10 bins of cos^2 and 8 of the azimuth over
  // n = 200000 directions: each count is binomial with p = 1/10 (1/8), standard
  // deviation sqrt(n p (1 - p)) = 134 (148); the bound is 5 of them. The mean
  // cosine is 2/3 with standard deviation sqrt(1/18 / n) = 5.3e-4; bound 3e-3.
  // A uniform hemisphere (cos uniform, so cos^2 crowded near 0) fails the
  // cos^2 bins by thousands; so does a polar sample without the square root.
  for (const Vec3 n : {normalize(Vec3{0.3f, -0.5f, 0.8f}), Vec3{0, 0, -1}, Vec3{0, 1, 0}}) {
    SCOPED_TRACE(testing::Message() << "n = " << n.x << " " << n.y << " " << n.z);
    Rng rng(2024);
    constexpr int kN = 200000;
    int cos2_bins[10] = {}, phi_bins[8] = {};
    double cos_sum = 0;
    // The azimuth in a basis of n's own, independent of the sampler's.
    const Vec3 a = std::fabs(n.x) < 0.9f ? Vec3{1, 0, 0} : Vec3{0, 1, 0};
    const Vec3 u = normalize(cross(n, a)), v = cross(n, u);
    for (int i = 0; i < kN; ++i) {
      const Vec3 d = sample_cosine_hemisphere(n, rng);
      ASSERT_NEAR(length(d), 1.0f, 1e-5f);
      const float c = dot(d, n);
      ASSERT_GE(c, -1e-6f);
      cos_sum += static_cast<double>(c);
      ++cos2_bins[std::min(9, static_cast<int>(c * c * 10.0f))];
      const double phi = std::atan2(static_cast<double>(dot(d, v)), static_cast<double>(dot(d, u))) + std::numbers::pi;
      ++phi_bins[std::min(7, static_cast<int>(phi / (2 * std::numbers::pi) * 8.0))];
    }
    for (int k = 0; k < 10; ++k) EXPECT_NEAR(cos2_bins[k], kN / 10.0, 5 * 134.0) << "cos^2 bin " << k;
    for (int k = 0; k < 8; ++k) EXPECT_NEAR(phi_bins[k], kN / 8.0, 5 * 148.0) << "azimuth bin " << k;
    EXPECT_NEAR(cos_sum / kN, 2.0 / 3.0, 3e-3);
  }
}

TEST(Ao, OpenPlaneIsOneAndARightAngleCornerIsAboutAHalf) {
  // Tolerance: the corner estimate is a binomial mean of n = 4096 rays with p = 1/2
  // (cosine weighting splits the hemisphere in half at a perpendicular wall), so its
  // standard deviation is sqrt(p (1 - p) / n) = 0.0078; 4 sigma = 0.031.
  const Scene plane = scene_from_triangles({{{-100, 0, -100}, {100, 0, 100}, {100, 0, -100}}, {{-100, 0, -100}, {-100, 0, 100}, {100, 0, 100}}});
  const Ctx p(plane);
  Rng rng(7);
  EXPECT_EQ(ambient_occlusion(p.ctx, {1, 0, 2}, {0, 1, 0}, 4096, kInfinity, rng, nullptr), 1.0f);
  const Scene corner = scene_from_triangles({{{-100, 0, -100}, {100, 0, 100}, {100, 0, -100}}, {{-100, 0, -100}, {-100, 0, 100}, {100, 0, 100}},
                                             {{0, 0, -100}, {0, 100, -100}, {0, 100, 100}}, {{0, 0, -100}, {0, 100, 100}, {0, 0, 100}}});
  const Ctx c(corner);
  // A point on the floor 1e-3 from the wall (on the wall's plane itself, rays along it would start in it).
  const float ao = ambient_occlusion(c.ctx, {1e-3f, 0.0f, 0.0f}, {0, 1, 0}, 4096, kInfinity, rng, nullptr);
  EXPECT_NEAR(ao, 0.5f, 0.031f);
}

/// ambient_occlusion draws its directions a group of 8 at a time before
/// tracing them: they must be the directions sample_cosine_hemisphere gives
/// from the same stream, one after another, and leave the stream where they
/// would. 13 samples cross a group's end; 50 points of a corner, where about
/// half the rays are blocked, make the open count depend on each direction.
TEST(Ao, DrawsTheSamplersDirectionsInOrderAndLeavesTheStreamAsTheyWould) {
  const Scene corner = scene_from_triangles({{{-100, 0, -100}, {100, 0, 100}, {100, 0, -100}}, {{-100, 0, -100}, {-100, 0, 100}, {100, 0, 100}},
                                             {{0, 0, -100}, {0, 100, -100}, {0, 100, 100}}, {{0, 0, -100}, {0, 100, 100}, {0, 0, 100}}});
  const Ctx c(corner);
  const Vec3 n{0, 1, 0};
  unsigned differ_from_all_open = 0;
  for (unsigned k = 0; k < 50; ++k) {
    const Vec3 p{0.01f + 0.02f * static_cast<float>(k), 0.0f, 0.5f};
    Rng rng(100 + k), ref(100 + k);
    const float ao = ambient_occlusion(c.ctx, p, n, 13, 5.0f, rng, nullptr);
    unsigned open = 0;
    for (int i = 0; i < 13; ++i) {
      const Ray r{p + n * c.ctx.epsilon, 0.0f, sample_cosine_hemisphere(n, ref), 5.0f};
      open += c.accel->occluded(r) ? 0u : 1u;
    }
    EXPECT_EQ(ao, static_cast<float>(open) / 13.0f) << "point " << k;
    EXPECT_EQ(rng.next_u32(), ref.next_u32()) << "point " << k << ": the stream was left elsewhere";
    differ_from_all_open += open < 13;
  }
  EXPECT_GT(differ_from_all_open, 25u) << "the corner blocks too few rays for the test to show anything";
}

TEST(Path, FurnaceConvergesToTheAnalyticValue) {
  // Inside a closed sphere of albedo 0.5 emitting radiance 1 everywhere, L = Le / (1 - albedo) = 2.
  Material m;
  m.diffuse = {0.5f, 0.5f, 0.5f};
  m.emission = {1, 1, 1};
  Scene s = make_sphere({0, 0, 0}, 1.0f, 24, m);
  s.camera = {{0, 0, 0}, {0, 0, -1}, {0, 1, 0}, 60};
  s.has_light = false;
  s.light.intensity = 0;
  const FrameData f(s, 0);
  auto accel = make_accel("bvh");
  accel->build(f.view(), BuildConfig{});
  const RenderContext ctx(*accel, s, f.view(), s.camera);
  IntegratorSettings is;
  is.max_depth = 200;
  RenderSettings rs;
  rs.width = rs.height = 4;
  rs.spp = 1024;
  rs.threads = 2;
  const RenderResult r = render(ctx, PathIntegrator(is), rs);
  double mean = 0;
  for (const Vec3& c : r.linear) mean += static_cast<double>(c.x);
  mean /= static_cast<double>(r.linear.size());
  EXPECT_NEAR(mean, 2.0, 0.02) << "within 1% at 1024 samples per pixel";
}

TEST(Path, ImagesAreBitIdenticalForOneAndTwoThreads) {
  MarblesParams p;
  p.marbles = 10;
  p.frames = 3;
  Scene s = make_marbles(p);
  s.sky = {0.3f, 0.35f, 0.4f};
  s.area_lights.push_back({{-1, 5, -1}, {2, 0, 0}, {0, 0, 2}, {3, 3, 3}});
  const FrameData f(s, 2);
  auto accel = make_accel("sbvh");
  accel->build(f.view(), BuildConfig{});
  const RenderContext ctx(*accel, s, f.view(), s.camera);
  for (const char* mode : {"path", "ao", "whitted"}) {
    RenderSettings rs;
    rs.width = 64;
    rs.height = 48;
    rs.spp = 4;
    rs.seed = 2;
    auto integrator = make_integrator(mode);
    rs.threads = 1;
    const RenderResult one = render(ctx, *integrator, rs);
    rs.threads = 2;
    const RenderResult two = render(ctx, *integrator, rs);
    EXPECT_EQ(one.image.rgb, two.image.rgb) << mode;
    rs.seed = 3;
    if (std::string(mode) != "whitted") {
      EXPECT_NE(render(ctx, *integrator, rs).image.rgb, one.image.rgb) << mode << ": the seed matters";
    }
  }
}

TEST(Integrators, ThoseThatSayTheyDrawNoRandomNumbersDrawNone) {
  // The renderer leaves the pixels' streams unseeded for an integrator whose
  // uses_random() is false (at one sample per pixel): its radiance() and
  // radiance_batch() must then leave every rng as it was. Marbles have
  // mirrors and glass, so Whitted's reflected and refracted rays are traced.
  MarblesParams p;
  p.marbles = 12;
  p.frames = 1;
  const Scene s = make_marbles(p);
  const Ctx c(s);
  const PinholeCamera cam(s.camera, 16, 16);
  std::vector<Ray> rays;
  for (unsigned y = 0; y < 16; ++y)
    for (unsigned x = 0; x < 16; ++x) rays.push_back(cam.ray(static_cast<float>(x) + 0.5f, static_cast<float>(y) + 0.5f));
  int draws_seen = 0;
  for (const std::string& mode : integrator_names()) {
    const auto integrator = make_integrator(mode, IntegratorSettings{});
    bool drew = false;
    for (std::size_t b = 0; b < rays.size(); b += 16) {
      std::vector<Rng> rngs, before;
      for (std::size_t i = 0; i < 16; ++i) rngs.push_back(pixel_rng(5, b + i));
      before = rngs;
      std::vector<Vec3> out(16);
      integrator->radiance_batch(c.ctx, std::span<const Ray>(rays.data() + b, 16), rngs, out, nullptr);
      for (std::size_t i = 0; i < 16; ++i) {
        Rng single = before[i];
        (void)integrator->radiance(c.ctx, rays[b + i], single, nullptr);
        drew = drew || rngs[i].next_u32() != Rng(before[i]).next_u32() || single.next_u32() != Rng(before[i]).next_u32();
      }
    }
    if (!integrator->uses_random()) {
      EXPECT_FALSE(drew) << mode << " says it draws no random numbers";
    }
    draws_seen += drew;
  }
  EXPECT_EQ(draws_seen, 2) << "ao and path draw (else this test could not see a draw)";
}

TEST(Path, AreaLightsCastSoftShadows) {
  // A floor, a small occluder above it and a wide area light above that: the
  // floor under the occluder's edge is in penumbra (between umbra and full light).
  Scene s = scene_from_triangles({{{-10, 0, -10}, {10, 0, 10}, {10, 0, -10}}, {{-10, 0, -10}, {-10, 0, 10}, {10, 0, 10}},
                                  {{-1, 1, -1}, {1, 1, 1}, {1, 1, -1}}, {{-1, 1, -1}, {-1, 1, 1}, {1, 1, 1}}});
  s.light.intensity = 0;
  s.area_lights.push_back({{-2, 3, -2}, {4, 0, 0}, {0, 0, 4}, {1, 1, 1}});
  const Ctx c(s);
  IntegratorSettings is;
  is.max_depth = 1;
  const PathIntegrator path(is);
  auto estimate = [&](float x) {
    Rng rng(11);
    double sum = 0;
    for (int i = 0; i < 2000; ++i) sum += static_cast<double>(path.radiance(c.ctx, {{x, 0.5f, 8}, 0, Vec3{x, 0, 0} - Vec3{x, 0.5f, 8}, kInfinity}, rng, nullptr).x);
    return sum / 2000;
  };
  // From x = 0 the occluder hides the whole light (umbra); from x = 2.5 none of it; x = 1.3 sees part.
  const double umbra = estimate(0.0f), penumbra = estimate(1.3f), lit = estimate(2.5f);
  EXPECT_EQ(umbra, 0.0);
  EXPECT_GT(penumbra, 0.1 * lit);
  EXPECT_LT(penumbra, 0.9 * lit);
}

}  // namespace
}  // namespace atracer::test
