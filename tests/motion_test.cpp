// Motion blur (issue 47): every motion-blur structure against the reference
// at the rays' own times, the reference itself against a scalar loop over the
// triangles lerped to each ray's time, and the structures' contract.
#include <gtest/gtest.h>

#include <cmath>
#include <sstream>

#include "atracer/accel/motion_accel.h"
#include "atracer/core/motion.h"
#include "atracer/scene/obj_loader.h"
#include "atracer/scene/procedural.h"
#include "conformance.h"
#include "test_util.h"

namespace atracer::test {
namespace {

/// Two frames of an animation as the shutter's open and close.
struct Shutter {
  Scene scene;
  FrameData open, close;
  Shutter(Scene s, std::size_t f) : scene(std::move(s)), open(scene, f), close(scene, f + 1) {}
};

/// The scalar reference: every triangle with its corners lerped to `time`,
/// tested one after another (the first of equal t wins).
bool scalar_closest(const Shutter& s, Ray ray, float time, bool watertight, Hit& hit) {
  const SceneView o = s.open.view(), c = s.close.view();
  bool found = false;
  for (std::size_t k = 0; k < o.triangle_count(); ++k) {
    Vec3 p[3];
    for (int j = 0; j < 3; ++j) {
      const std::uint32_t v = o.indices[3 * k + static_cast<std::size_t>(j)];
      p[j] = lerp_point(o.positions[v], c.positions[v], time);
    }
    float t, u, v;
    const bool h = watertight ? intersect_triangle_watertight(ShearedRay(ray), ray.tmin, ray.tmax, p[0], p[1], p[2], t, u, v)
                              : intersect_triangle(ray.org, ray.dir, ray.tmin, ray.tmax, p[0], p[1], p[2], t, u, v);
    if (h) {
      ray.tmax = t;
      hit = {t, static_cast<std::uint32_t>(k), u, v};
      found = true;
    }
  }
  return found;
}

/// Rays of the conformance classes (every `step`-th), each with a time:
/// uniform in [0, 1), and the shutter's two ends exactly for a few.
struct TimedRays {
  std::vector<Ray> rays;
  std::vector<float> times;
};
TimedRays timed_rays(const SceneView& view, const Camera& camera, std::uint64_t seed, std::size_t step = 1) {
  TimedRays out;
  const std::vector<Ray> all = conformance_rays(view, camera, seed);
  Rng rng(seed + 1);
  for (std::size_t i = 0; i < all.size(); i += step) {
    out.rays.push_back(all[i]);
    const unsigned pick = rng.below(50);
    out.times.push_back(pick == 0 ? 0.0f : pick == 1 ? 1.0f : rng.uniform());
  }
  return out;
}

/// Compares `a` with `ref` on every ray at its time: closest hit (single
/// ray and batch), and any hit with tmax the whole ray and half the closest
/// t. `exact`: the same t and triangle bit for bit (atracer's own
/// structures, or a tie); else Embree's rule (it lerps and tests triangles
/// in its own roundings): t within 1e-4 relative, and at most 1% of the rays
/// otherwise (a quarter of them are aimed exactly at vertices and edges).
std::string compare_motion(const MotionAccel& a, const MotionAccel& ref, const TimedRays& tr, bool exact, const SceneView& open,
                           const SceneView& close) {
  // Another triangle at the same t is a tie (a ray through an edge or a
  // vertex two triangles share) when that triangle, lerped to the ray's
  // time, is hit there too.
  auto tie = [&](const Ray& ray, float time, const Hit& got, const Hit& want) {
    if (got.t != want.t || got.prim >= open.triangle_count()) return false;
    Vec3 p[3];
    for (int j = 0; j < 3; ++j) {
      const std::uint32_t v = open.indices[3 * std::size_t{got.prim} + static_cast<std::size_t>(j)];
      p[j] = lerp_point(open.positions[v], close.positions[v], time);
    }
    float t, u, v;
    const bool h = a.watertight() ? intersect_triangle_watertight(ShearedRay(ray), ray.tmin, kInfinity, p[0], p[1], p[2], t, u, v)
                                  : intersect_triangle(ray.org, ray.dir, ray.tmin, kInfinity, p[0], p[1], p[2], t, u, v);
    return h && t == want.t;
  };
  std::size_t bad = 0, loose = 0;
  std::ostringstream first;
  const std::size_t n = tr.rays.size();
  std::vector<Ray> batch(tr.rays);
  std::vector<Hit> batch_hits(n);
  a.intersect_batch_at(batch, tr.times, batch_hits);
  std::vector<Ray> half(tr.rays);
  std::vector<Hit> ref_hits(n);
  for (std::size_t i = 0; i < n; ++i) {
    Ray r = tr.rays[i];
    ref.intersect_at(r, tr.times[i], ref_hits[i]);
    half[i].tmax = half_tmax(ref_hits[i]);
  }
  std::vector<std::uint8_t> occ(n, 2), occ_half(n, 2);
  a.occluded_batch_at(tr.rays, tr.times, occ);
  a.occluded_batch_at(half, tr.times, occ_half);
  for (std::size_t i = 0; i < n; ++i) {
    const Hit& b = ref_hits[i];
    Ray r = tr.rays[i];
    Hit h;
    const bool hit = a.intersect_at(r, tr.times[i], h);
    const bool batch_hit = batch[i].tmax < tr.rays[i].tmax;
    bool ok = hit == b.valid() && batch_hit == hit;
    if (ok && hit) {
      ok = exact ? (h.prim == b.prim ? h.t == b.t : tie(tr.rays[i], tr.times[i], h, b)) &&
                       (batch_hits[i].prim == b.prim ? batch_hits[i].t == b.t : tie(tr.rays[i], tr.times[i], batch_hits[i], b))
                 : std::fabs(h.t - b.t) <= 1e-4f * std::fabs(b.t) && std::fabs(batch_hits[i].t - b.t) <= 1e-4f * std::fabs(b.t);
    }
    const bool any_ok = (a.occluded_at(tr.rays[i], tr.times[i]) == b.valid()) && (occ[i] == (b.valid() ? 1 : 0)) &&
                        (a.occluded_at(half[i], tr.times[i]) == ref.occluded_at(half[i], tr.times[i])) &&
                        (occ_half[i] == (ref.occluded_at(half[i], tr.times[i]) ? 1 : 0));
    if (ok && any_ok) continue;
    if (!exact && ++loose <= n / 100) continue;
    if (bad++ == 0)
      first << " first: ray " << i << " at time " << tr.times[i] << ": reference "
            << (b.valid() ? std::to_string(b.prim) + " t=" + std::to_string(b.t) : "miss") << ", " << a.name() << " "
            << (hit ? std::to_string(h.prim) + " t=" + std::to_string(h.t) : "miss") << (any_ok ? "" : " (any hit differs)");
  }
  if (!bad) return "";
  return a.name() + ": " + std::to_string(bad) + " of " + std::to_string(n) + " rays differ;" + first.str();
}

/// compare_motion of structure `name` against brute force, both built for `s` in one triangle-test mode.
std::string compare_built(const std::string& name, const Shutter& s, const TimedRays& tr, bool watertight, bool exact) {
  BuildConfig config;
  config.watertight = watertight;
  auto ref = make_motion_accel("brute");
  ref->build_motion(s.open.view(), s.close.view(), config);
  auto a = make_motion_accel(name);
  a->build_motion(s.open.view(), s.close.view(), config);
  return compare_motion(*a, *ref, tr, exact, s.open.view(), s.close.view());
}

Shutter exploded_random(unsigned triangles, std::uint64_t seed) {
  return Shutter(make_explode(make_random_triangles(triangles, seed), 4, seed + 7), 2);
}

TEST(MotionReference, BruteEqualsTheScalarLoopAtEveryTime) {
  const Shutter s = exploded_random(kSanitized ? 300 : 1500, 11);
  const TimedRays tr = timed_rays(s.open.view(), s.scene.camera, 5, kSanitized ? 40 : 8);
  for (const bool watertight : {false, true}) {
    BuildConfig config;
    config.watertight = watertight;
    auto brute = make_motion_accel("brute");
    brute->build_motion(s.open.view(), s.close.view(), config);
    std::size_t hits = 0, bad = 0;
    for (std::size_t i = 0; i < tr.rays.size(); ++i) {
      Hit want, got;
      Ray a = tr.rays[i], b = tr.rays[i];
      const bool w = scalar_closest(s, a, tr.times[i], watertight, want);
      const bool g = brute->intersect_at(b, tr.times[i], got);
      hits += w;
      bad += w != g || (w && (want.t != got.t || want.prim != got.prim || want.u != got.u || want.v != got.v));
      bad += brute->occluded_at(tr.rays[i], tr.times[i]) != w;
    }
    EXPECT_EQ(bad, 0u) << (watertight ? "watertight" : "Moeller-Trumbore");
    EXPECT_GT(hits, tr.rays.size() / 10);  // the rays do meet the moving triangles
  }
}

TEST(MotionReference, TimeZeroIsTheShuttersOpen) {
  const Shutter s = exploded_random(800, 3);
  const TimedRays tr = timed_rays(s.open.view(), s.scene.camera, 9, kSanitized ? 40 : 10);
  auto mb = make_motion_accel("bvh8");
  mb->build_motion(s.open.view(), s.close.view(), BuildConfig{});
  auto open = make_accel("brute"), close = make_accel("brute");
  open->build(s.open.view(), BuildConfig{});
  close->build(s.close.view(), BuildConfig{});
  std::size_t moved = 0, near_close = 0;
  for (const Ray& ray : tr.rays) {
    Ray a = ray, b = ray;
    Hit ha, hb;
    const bool want = open->intersect(a, ha);
    ASSERT_EQ(mb->intersect_at(b, 0.0f, hb), want);
    if (want) {
      ASSERT_TRUE(ha.t == hb.t && ha.prim == hb.prim);
    }
    // Accel's own calls trace at time 0.
    Ray c = ray;
    Hit hc;
    ASSERT_EQ(mb->intersect(c, hc), want);
    // At time 1 the corners are the close's to an ulp.
    Ray d = ray, e = ray;
    Hit hd, he;
    const bool at_close = close->intersect(d, hd);
    near_close += mb->intersect_at(e, 1.0f, he) == at_close && (!at_close || std::fabs(he.t - hd.t) <= 1e-5f * hd.t);
    moved += want != at_close || ha.prim != hd.prim;
  }
  EXPECT_GT(moved, tr.rays.size() / 20);  // the two ends differ
  EXPECT_GE(near_close, tr.rays.size() - tr.rays.size() / 200);
}

class MotionStructure : public ::testing::TestWithParam<std::string> {};

TEST_P(MotionStructure, AgreesWithBruteOnGeneratedScenes) {
  const bool exact = GetParam().rfind("embree", 0) != 0;
  const Shutter s = exploded_random(kSanitized ? 500 : 3000, 21);
  const TimedRays tr = timed_rays(s.open.view(), s.scene.camera, 31, kSanitized ? 20 : 2);
  for (const bool watertight : {false, true}) {
    EXPECT_EQ(compare_built(GetParam(), s, tr, watertight, exact), "") << (watertight ? "watertight" : "Moeller-Trumbore");
  }
}

TEST_P(MotionStructure, RefitMovesBothEnds) {
  const bool exact = GetParam().rfind("embree", 0) != 0;
  const Scene scene = make_deform(make_closed_mesh("icosphere", kSanitized ? 3 : 4), 4, 5);
  const FrameData f0(scene, 0), f1(scene, 1), f2(scene, 2);
  auto a = make_motion_accel(GetParam());
  a->build_motion(f0.view(), f1.view(), BuildConfig{});
  a->refit_motion(f1.view(), f2.view());
  auto ref = make_motion_accel("brute");
  ref->build_motion(f1.view(), f2.view(), BuildConfig{});
  const TimedRays tr = timed_rays(f1.view(), scene.camera, 41, kSanitized ? 20 : 4);
  EXPECT_EQ(compare_motion(*a, *ref, tr, exact, f1.view(), f2.view()), "");
  // A refit to other triangles is refused and leaves the structure as it was.
  const Scene other = make_random_triangles(10, 1);
  const FrameData g(other, 0);
  EXPECT_THROW(a->refit_motion(g.view(), g.view()), Error);
  EXPECT_EQ(compare_motion(*a, *ref, tr, exact, f1.view(), f2.view()), "");
}

TEST_P(MotionStructure, HoldOutMeshAtTenThousandRandomTimes) {
  // The bar: a mesh no structure was tuned on (the armadillo), a
  // procedural animation (the explosion), 10,000 random rays at random times.
  ATRACER_REQUIRE_SHARED_SCENES();
  const bool exact = GetParam().rfind("embree", 0) != 0;
  const Scene base = load_obj_sequence({shared_scenes() + "/armadillo-50k/armadillo.obj"});
  const Shutter s(make_explode(base, 5, 77), 3);
  const TimedRays tr = timed_rays(s.open.view(), s.scene.camera, 57, kSanitized ? 25 : 1);
  EXPECT_EQ(compare_built(GetParam(), s, tr, false, exact), "");
}

TEST_P(MotionStructure, AgreesWithBruteFarFromTheOrigin) {
  // The lerps round by ulps of the coordinates, not of the distance from the
  // ray's origin: a scene at 3e4 traced by rays that start among its triangles.
  if (GetParam().rfind("embree", 0) == 0)
    GTEST_SKIP() << "Embree lerps in its own roundings: at 3e4 its t parts from the reference's by ulps of the coordinates";
  const bool exact = true;
  const Scene base = make_explode(make_random_triangles(kSanitized ? 400 : 2000, 61), 4, 62);
  std::vector<std::vector<Vec3>> frames;
  for (std::size_t f = 0; f < base.frame_count(); ++f) {
    std::vector<Vec3> p;
    base.frames->positions(f, p);
    for (Vec3& v : p) v = v + Vec3{3e4f, -2e4f, 1e4f};
    frames.push_back(std::move(p));
  }
  Scene moved = base;
  moved.frames = std::make_shared<StoredFrames>(std::move(frames));
  moved.camera.eye = moved.camera.eye + Vec3{3e4f, -2e4f, 1e4f};
  moved.camera.look_at = moved.camera.look_at + Vec3{3e4f, -2e4f, 1e4f};
  const Shutter s(std::move(moved), 2);
  const TimedRays tr = timed_rays(s.open.view(), s.scene.camera, 63, kSanitized ? 20 : 2);
  for (const bool watertight : {false, true}) {
    EXPECT_EQ(compare_built(GetParam(), s, tr, watertight, exact), "") << (watertight ? "watertight" : "Moeller-Trumbore");
  }
}

std::vector<std::string> motion_structures_under_test() {
  std::vector<std::string> out;
  for (const auto& n : motion_accel_names())
    if (n != "brute" && n != "embree-low" && n != "embree-high") out.push_back(n);
  return out;
}
INSTANTIATE_TEST_SUITE_P(All, MotionStructure, ::testing::ValuesIn(motion_structures_under_test()), structure_param_name);

TEST(MotionAccel, OtherStructuresAndMismatchedViewsAreRefused) {
  expect_error([] { (void)make_motion_accel("sbih"); }, {"sbih", "no motion blur", "bvh8", "brute"});
  const Scene a = make_random_triangles(10, 1), b = make_random_triangles(12, 1);
  const FrameData fa(a, 0), fb(b, 0);
  for (const auto& name : motion_accel_names()) {
    auto m = make_motion_accel(name);
    expect_error([&] { m->build_motion(fa.view(), fb.view(), BuildConfig{}); }, {"motion blur"});
  }
  EXPECT_TRUE(time_in_shutter(0.0f) && time_in_shutter(1.0f) && time_in_shutter(0.5f));
  EXPECT_FALSE(time_in_shutter(-0.0001f) || time_in_shutter(1.0001f) || time_in_shutter(std::nanf("")));
}

/// lerp_point keeps a point that does not move where it is at every time,
/// so a static build's answers are the static structure's, bit for bit.
TEST(MotionAccel, AnUnmovingBuildIsTheStaticStructure) {
  const Scene s = make_random_triangles(2000, 4);
  const FrameData f(s, 0);
  auto mb = make_motion_accel("bvh8");
  mb->build(f.view(), BuildConfig{});
  auto brute = make_accel("brute");
  brute->build(f.view(), BuildConfig{});
  const TimedRays tr = timed_rays(f.view(), s.camera, 8, kSanitized ? 40 : 5);
  for (std::size_t i = 0; i < tr.rays.size(); ++i) {
    Ray a = tr.rays[i], b = tr.rays[i];
    Hit ha, hb;
    ASSERT_EQ(mb->intersect_at(a, tr.times[i], ha), brute->intersect(b, hb)) << "ray " << i;
    ASSERT_TRUE(ha.t == hb.t) << "ray " << i;
    if (ha.prim != hb.prim) {  // a tie: the other triangle is hit at that t too
      const Triangle t = f.view().triangle(ha.prim);
      float tt, u, v;
      ASSERT_TRUE(intersect_triangle(tr.rays[i].org, tr.rays[i].dir, 0, kInfinity, t.p0, t.p1, t.p2, tt, u, v) && tt == hb.t);
    }
  }
}

}  // namespace
}  // namespace atracer::test
