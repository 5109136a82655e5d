// -fpb auto (app/render_farm.h, FrameRenderer::update): refit every frame and
// rebuild when the refitted tree's SAH cost (Accel::sah_cost(), computed in
// the refit's own sweep) has grown past --rebuild-threshold times its cost
// after the last build. An exploding scene must trigger it, a static one
// never; every structure still agrees with brute force after the rebuilds.
#include <gtest/gtest.h>

#include <memory>

#include "atracer/app/options.h"
#include "atracer/app/render_farm.h"
#include "atracer/scene/procedural.h"
#include "conformance.h"
#include "test_util.h"

namespace atracer::test {
namespace {

/// Frame 0 of `base`, `frames` times over: nothing moves.
Scene still(const Scene& base, std::size_t frames) {
  Scene s = base;
  const FrameData f(base, 0);
  const std::vector<Vec3> p(f.view().positions.begin(), f.view().positions.end());
  s.frames = std::make_shared<StoredFrames>(std::vector<std::vector<Vec3>>(frames, p));
  return s;
}

Scene exploding() { return make_explode(make_closed_mesh("icosphere", kSanitized ? 4 : 5), 16, 3); }

class AutoRebuild : public ::testing::TestWithParam<std::string> {};

TEST_P(AutoRebuild, AStaticSceneIsNeverRebuilt) {
  const Scene scene = still(exploding(), 8);
  const Options o = parse("render --structure " + GetParam() + " -fpb auto -res 8 8 -q");
  FrameRenderer r(o, scene);
  const FrameStats first = r.update(0, true);
  EXPECT_TRUE(first.rebuilt);
  EXPECT_EQ(first.rebuild_reason, RebuildReason::start);
  EXPECT_GT(first.sah_cost, 1.0) << "a tree over triangles costs at least its root";
  for (std::size_t f = 1; f < 8; ++f) {
    const FrameStats s = r.update(f, false);
    EXPECT_FALSE(s.rebuilt) << "frame " << f << ": " << rebuild_reason_name(s.rebuild_reason);
    EXPECT_DOUBLE_EQ(s.sah_cost, first.sah_cost) << "a refit to the same positions keeps the cost";
  }
}

TEST_P(AutoRebuild, AnExplodingSceneIsRebuiltWhenItsCostCrossesTheThresholdAndStillAgreesWithBruteForce) {
  const Scene scene = exploding();
  const double threshold = 1.3;
  const Options o = parse("render --structure " + GetParam() + " -fpb auto --rebuild-threshold 1.3 -res 8 8 -q");
  FrameRenderer r(o, scene);
  double built = 0;
  std::size_t sah_rebuilds = 0, refits = 0;
  for (std::size_t f = 0; f < scene.frame_count(); ++f) {
    const FrameStats s = r.update(f, f == 0);
    ASSERT_GT(s.sah_cost, 0.0) << "frame " << f;
    if (s.rebuilt) {
      EXPECT_EQ(s.rebuild_reason, f == 0 ? RebuildReason::start : RebuildReason::sah) << "frame " << f;
      built = s.sah_cost;
      sah_rebuilds += f > 0;
    } else {
      ++refits;
      EXPECT_EQ(s.rebuild_reason, RebuildReason::none);
      EXPECT_LE(s.sah_cost, threshold * built) << "frame " << f << ": a refit past the threshold must rebuild";
    }
    if ((!kSanitized && f % 5 == 0) || f + 1 == scene.frame_count()) {
      // Conformance of whatever the policy left: a fresh or a refitted tree.
      const FrameData fd(scene, f);
      const auto rays = conformance_rays(fd.view(), scene.camera_at(f), 40 + f, kSanitized ? 1 : 2);
      const std::string bad = compare_with_reference(r.accel(), fd.view(), rays, brute_reference(fd.view(), rays));
      EXPECT_EQ(bad, "") << "frame " << f;
    }
  }
  EXPECT_GT(sah_rebuilds, 0u) << "an explosion degrades a refitted tree past 1.3x";
  EXPECT_GT(refits, 0u) << "the first frames of an explosion refit";
}

/// Whether the structure `r` holds agrees with brute force on frame f.
void expect_conforms(const FrameRenderer& r, const Scene& scene, std::size_t f) {
  const FrameData fd(scene, f);
  const auto rays = conformance_rays(fd.view(), scene.camera_at(f), 70 + f, 1);
  EXPECT_EQ(compare_with_reference(r.accel(), fd.view(), rays, brute_reference(fd.view(), rays)), "") << "frame " << f;
}

// --async-rebuild N: the rebuild a refit asks for runs on a worker while the
// frame keeps the refitted tree ("sah-async"); exactly N frames later the
// worker's tree, refitted to that frame, replaces it ("swap"). Every swapped
// tree agrees with brute force, and a second run gives the same frames.
TEST_P(AutoRebuild, AsyncRebuildsSwapExactlyLagFramesLaterAgreeWithBruteForceAndRepeat) {
  const Scene scene = exploding();
  const unsigned lag = 2;
  const Options o = parse("render --structure " + GetParam() + " -fpb auto --async-rebuild 2 -res 8 8 -q");
  std::vector<RebuildReason> reasons;
  std::vector<double> costs;
  std::size_t swaps = 0;
  {
    FrameRenderer r(o, scene);
    constexpr std::size_t kNone = ~std::size_t{0};
    std::size_t asked = kNone;  // the frame whose build the worker runs
    for (std::size_t f = 0; f < scene.frame_count(); ++f) {
      const FrameStats s = r.update(f, f == 0);
      reasons.push_back(s.rebuild_reason);
      costs.push_back(s.sah_cost);
      if (s.rebuild_reason == RebuildReason::async) {
        EXPECT_EQ(asked, kNone) << "frame " << f << ": one worker build at a time";
        EXPECT_FALSE(s.rebuilt) << "frame " << f << " renders with the refitted tree";
        asked = f;
      } else if (s.rebuild_reason == RebuildReason::swap) {
        ASSERT_NE(asked, kNone) << "frame " << f << ": a swap nobody asked for";
        EXPECT_EQ(f, asked + lag);
        EXPECT_TRUE(s.rebuilt);
        asked = kNone;
        ++swaps;
        expect_conforms(r, scene, f);
      } else if (f > 0) {
        EXPECT_EQ(s.rebuild_reason, RebuildReason::none) << "frame " << f << ": " << rebuild_reason_name(s.rebuild_reason);
        if (asked != kNone) {
          EXPECT_LT(f, asked + lag) << "the swap is due";
        }
      }
    }
    expect_conforms(r, scene, scene.frame_count() - 1);
  }
  EXPECT_GT(swaps, 0u) << "an explosion asks for rebuilds, and their trees must arrive";
  FrameRenderer again(o, scene);
  for (std::size_t f = 0; f < scene.frame_count(); ++f) {
    const FrameStats s = again.update(f, f == 0);
    EXPECT_EQ(s.rebuild_reason, reasons[f]) << "frame " << f << ": a fixed lag gives the same frames on every run";
    EXPECT_DOUBLE_EQ(s.sah_cost, costs[f]) << "frame " << f;
  }
}

// --async-rebuild ready: the swap comes when the worker is done, so which
// frame takes it depends on timing; whatever frame it is, the tree agrees
// with brute force.
TEST_P(AutoRebuild, AsyncRebuildsWhenReadyAgreeWithBruteForce) {
  const Scene scene = exploding();
  const Options o = parse("render --structure " + GetParam() + " -fpb auto --async-rebuild ready -res 8 8 -q");
  FrameRenderer r(o, scene);
  std::size_t asked = 0, swaps = 0;
  for (std::size_t f = 0; f < scene.frame_count(); ++f) {
    const FrameStats s = r.update(f, f == 0);
    asked += s.rebuild_reason == RebuildReason::async;
    if (s.rebuild_reason == RebuildReason::swap) {
      ++swaps;
      expect_conforms(r, scene, f);
    }
    EXPECT_NE(s.rebuild_reason, RebuildReason::sah) << "frame " << f << ": with --async-rebuild no build waits";
    EXPECT_LE(swaps, asked);
  }
  EXPECT_GT(asked, 0u);
  expect_conforms(r, scene, scene.frame_count() - 1);
}

std::vector<std::string> refittable() {
  std::vector<std::string> out;
  for (const auto& n : structures_under_test())
    if (make_accel(n)->supports_refit()) out.push_back(n);
  return out;
}

INSTANTIATE_TEST_SUITE_P(All, AutoRebuild, ::testing::ValuesIn(refittable()), structure_param_name);

TEST(AutoRebuild, TheThresholdBelongsToAutoAndIsAFactorOfAtLeastOne) {
  expect_error([] { parse("render -fpb 4 --rebuild-threshold 1.5"); }, {"--rebuild-threshold", "-fpb auto"});
  expect_error([] { parse("render -fpb auto --rebuild-threshold 0.5"); }, {"--rebuild-threshold", "at least 1"});
  expect_error([] { parse("render -fpb sometimes"); }, {"-fpb"});
  const Options o = parse("render -fpb auto");
  EXPECT_TRUE(o.rebuild_auto);
  EXPECT_DOUBLE_EQ(o.rebuild_threshold, 1.3);
  EXPECT_FALSE(o.async_rebuild);
}

// -fpb auto weighs cost unless told otherwise; a threshold given on its own
// asks for the rule it belongs to, so old command lines keep their meaning.
TEST(AutoRebuild, TheCostRuleIsTheDefaultAndAThresholdAlonePicksTheThresholdRule) {
  EXPECT_TRUE(parse("render -fpb auto").rebuild_rule_cost);
  EXPECT_EQ(rebuild_policy(parse("render -fpb auto")).rule, RebuildPolicy::Rule::cost);
  EXPECT_FALSE(parse("render -fpb auto --rebuild-threshold 1.5").rebuild_rule_cost);
  EXPECT_EQ(rebuild_policy(parse("render -fpb auto --rebuild-threshold 1.5")).rule, RebuildPolicy::Rule::threshold);
  EXPECT_TRUE(parse("render -fpb auto --rebuild-rule cost --rebuild-threshold 1.5").rebuild_rule_cost);
  EXPECT_FALSE(parse("render -fpb auto --rebuild-rule threshold").rebuild_rule_cost);
  expect_error([] { parse("render -fpb auto --rebuild-rule sometimes"); }, {"--rebuild-rule", "expected threshold or cost"});
  expect_error([] { parse("render -fpb 4 --rebuild-rule cost"); }, {"--rebuild-rule", "-fpb auto"});
}

TEST(AutoRebuild, AsyncRebuildBelongsToAutoAndTakesReadyOrALag) {
  expect_error([] { parse("render -fpb 4 --async-rebuild ready"); }, {"--async-rebuild", "-fpb auto"});
  expect_error([] { parse("render -fpb auto --async-rebuild soon"); }, {"--async-rebuild"});
  expect_error([] { parse("render -fpb auto --async-rebuild 0"); }, {"--async-rebuild"});
  const Options ready = parse("render -fpb auto --async-rebuild ready");
  EXPECT_TRUE(ready.async_rebuild);
  EXPECT_EQ(ready.async_lag, 0u);
  const Options lag = parse("render -fpb auto --async-rebuild 3");
  EXPECT_TRUE(lag.async_rebuild);
  EXPECT_EQ(lag.async_lag, 3u);
}

}  // namespace
}  // namespace atracer::test
