// The animation layer (anim/updater.h) on its own: the reasons it builds for
// (start, gap on a jump, a step back or a wrap, period), and the cost rule of
// -fpb auto --rebuild-rule cost (ski rental) against a fake clock: it builds
// at the first frame whose accumulated extra render time reaches the build's.
#include "atracer/anim/updater.h"
#include "atracer/scene/procedural.h"
#include "test_util.h"

namespace atracer::test {
namespace {

Scene exploding(unsigned frames) { return make_explode(make_closed_mesh("icosphere", 3), frames, 3); }

RebuildPolicy every(unsigned n) {
  RebuildPolicy p;
  p.every = n;
  return p;
}

TEST(StructureUpdater, AJumpAStepBackAndAWrapEachBuild) {
  const Scene scene = exploding(8);
  StructureUpdater u(scene, "bvh8", BuildConfig{}, every(1000));
  const std::vector<std::pair<std::size_t, RebuildReason>> steps = {
      {0, RebuildReason::start}, {1, RebuildReason::none}, {2, RebuildReason::none}, {5, RebuildReason::gap},
      {4, RebuildReason::gap},   {5, RebuildReason::none}, {7, RebuildReason::gap}, {0, RebuildReason::gap},
      {1, RebuildReason::none}};
  for (const auto& [f, reason] : steps) {
    const UpdateStats s = u.update(f);
    EXPECT_EQ(s.frame, f);
    EXPECT_EQ(s.reason, reason) << "frame " << f;
    EXPECT_EQ(s.rebuilt, reason != RebuildReason::none) << "frame " << f;
    EXPECT_EQ(u.current_frame(), f);
    EXPECT_GT(s.sah_cost, 0);
  }
}

TEST(StructureUpdater, PeriodsAndAChunkThatStartsInsideOne) {
  const Scene scene = exploding(10);
  StructureUpdater u(scene, "sbvh", BuildConfig{}, every(4));
  for (std::size_t f = 0; f < 10; ++f)
    EXPECT_EQ(u.update(f).rebuilt, f % 4 == 0) << f;
  // Planned, a chunk starting at frame 6 builds at 4 and refits to 6, as one process did.
  StructureUpdater v(scene, "sbvh", BuildConfig{}, every(4));
  EXPECT_TRUE(v.plan({6, 7, 8, 9}).empty()) << "the periods are the chunks";
  const UpdateStats s = v.update(6, true);
  EXPECT_FALSE(s.rebuilt);
  StructureUpdater w(scene, "sbvh", BuildConfig{}, every(4));
  for (std::size_t f = 0; f < 6; ++f) (void)w.update(f);
  EXPECT_EQ(s.sah_cost, w.update(6).sah_cost) << "the same tree";
  EXPECT_EQ(v.update(8, true).reason, RebuildReason::period) << "as one run's row says";
  // Unplanned (the viewer, Python) it builds at once.
  StructureUpdater x(scene, "sbvh", BuildConfig{}, every(4));
  EXPECT_EQ(x.update(6, true).reason, RebuildReason::start);
  EXPECT_EQ(x.update(9).reason, RebuildReason::gap);
}

/// Frames 1..last updated after render times of 10, 11, 12, ... ms (the
/// previous frame's, as a frame loop reports them); their reasons.
std::vector<RebuildReason> rising_renders(StructureUpdater& u, std::size_t last) {
  std::vector<RebuildReason> reasons;
  double render = 10;
  for (std::size_t f = 1; f <= last; ++f) {
    u.record_render_ms(render);
    render += 1;
    reasons.push_back(u.update(f).reason);
  }
  return reasons;
}

TEST(StructureUpdater, TheCostRuleBuildsWhenTheExtraRenderTimeReachesTheBuildTime) {
  const Scene scene = exploding(12);
  RebuildPolicy p;
  p.rule = RebuildPolicy::Rule::cost;
  p.threshold = 1e9;  // the threshold rule would never build: what builds here is the cost rule
  double now = 0;
  StructureUpdater u(scene, "bvh", BuildConfig{}, p, [&] { return now += 5.0; });  // every build takes 5 ms
  ASSERT_EQ(u.update(0).reason, RebuildReason::start);
  // Render times 10, 11, 12, 13 ms: extra 0, 1, 3, 6 ms since the build. The
  // refit of frame 4 finds 6 >= 5 and builds.
  const std::vector<RebuildReason> reasons = rising_renders(u, 6);
  EXPECT_EQ(reasons, (std::vector<RebuildReason>{RebuildReason::none, RebuildReason::none, RebuildReason::none,
                                                 RebuildReason::cost, RebuildReason::none, RebuildReason::none}));
  // After the build the extra time counts from the next frame's render (14 ms) afresh.
  EXPECT_EQ(std::string(rebuild_reason_name(RebuildReason::cost)), "cost");
}

// --async-rebuild with the cost rule: the frame the rule names starts the
// worker ("sah-async") and keeps its refitted tree; `lag` frames later the
// worker's tree replaces it.
TEST(StructureUpdater, TheCostRuleWorksWithAsyncRebuilds) {
  const Scene scene = exploding(12);
  RebuildPolicy p;
  p.rule = RebuildPolicy::Rule::cost;
  p.threshold = 1e9;
  p.async = true;
  p.async_lag = 2;
  double now = 0;
  StructureUpdater u(scene, "bvh", BuildConfig{}, p, [&] { return now += 5.0; });  // the worker does not read the clock
  ASSERT_EQ(u.update(0).reason, RebuildReason::start);
  const std::vector<RebuildReason> reasons = rising_renders(u, 7);
  EXPECT_EQ(reasons, (std::vector<RebuildReason>{RebuildReason::none, RebuildReason::none, RebuildReason::none,
                                                 RebuildReason::async, RebuildReason::none, RebuildReason::swap,
                                                 RebuildReason::none}));
}

TEST(StructureUpdater, BadPoliciesAreErrors) {
  const Scene scene = exploding(2);
  RebuildPolicy p;
  p.every = 0;
  expect_error([&] { StructureUpdater u(scene, "bvh", BuildConfig{}, p); }, {"N >= 1"});
  p = RebuildPolicy{};
  p.async = true;
  expect_error([&] { StructureUpdater u(scene, "bvh", BuildConfig{}, p); }, {"automatic rule"});
  expect_error([] { (void)RebuildPolicy::parse("often"); }, {"often"});
  EXPECT_EQ(RebuildPolicy::parse("auto", 1.5).rule, RebuildPolicy::Rule::cost) << "-fpb auto's default rule";
  EXPECT_EQ(RebuildPolicy::parse("auto", 1.5, RebuildPolicy::Rule::threshold).rule, RebuildPolicy::Rule::threshold);
  EXPECT_EQ(RebuildPolicy::parse("4").every, 4u);
}

}  // namespace
}  // namespace atracer::test
