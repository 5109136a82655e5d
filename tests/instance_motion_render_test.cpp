// Motion-blurred frames of a scene of turning instances (issue 47): the
// updater's two levels render the time integral of instant frames of the
// instances where they are, on any thread count. (Their rays against brute
// force: instance_motion_test.cpp.)
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "atracer/anim/updater.h"
#include "atracer/scene/procedural.h"
#include "motion_util.h"
#include "test_util.h"

namespace atracer::test {
namespace {

/// make_rigid's parts of an icosphere, each turning by 36 to 108 degrees a
/// frame about its own point, with a camera and a light on them.
Scene spinning_parts() {
  Scene scene = make_rigid(make_closed_mesh("icosphere", 3), 6, 9);
  const BBox box = FrameData(scene, 0).view().bounds();
  const Vec3 c = box.center();
  const float d = length(box.extent());
  scene.camera = Camera{c + Vec3{0, 0.3f * d, 1.1f * d}, c, {0, 1, 0}, 45.0f};
  scene.light.position = c + Vec3{d, 2 * d, d};
  return scene;
}

// A frame of turning instances rendered with --shutter 1 --spp 64 through
// the updater's two levels is the mean of 64 instant frames at the strata's
// midpoints, each the instances placed where they are then and traced by
// brute force (within the noise the 64 instants show); the shutter's open
// alone is not.
TEST(InstancedMotion, ABlurredFrameIsTheMeanOfInstantFramesOfTheInstances) {
  const Scene scene = spinning_parts();
  // The instants jitter inside each pixel too (kInstantSpp samples), as the
  // blurred frame's samples do: the sharp edges and shadows of the parts
  // make a pixel's centre another value than its area (at one sample, 0.92
  // of the blocks matched on a torus).
  constexpr unsigned kSize = 32, kSpp = 64, kInstantSpp = 8;
  constexpr std::size_t kFrame = 2;
  StructureUpdater up(scene, "bvh8", BuildConfig{}, RebuildPolicy{}, {}, Shutter{1.0f, 0.0f});
  up.update(kFrame);
  const ShutterFrames& ends = *up.shutter_frames();
  RenderContext ctx(up.accel(), scene, ends.open(), ends.open_camera());
  ctx.set_motion(*up.motion(), ends.close(), ends.close_camera());
  const std::vector<Vec3> blurred = render_linear(ctx, "raycast", kSize, kSpp, 2);
  std::vector<Vec3> sum(kSize * kSize), sum_sq(kSize * kSize), first;
  for (unsigned k = 0; k < kSpp; ++k) {
    const float t = (static_cast<float>(k) + 0.5f) / kSpp;
    const std::vector<Vec3> pos = instances_at(scene, ends.open(), static_cast<double>(kFrame) + static_cast<double>(t));
    SceneView at = ends.open();
    at.positions = pos;
    auto brute = make_accel("brute");
    brute->build(at, BuildConfig{});
    const std::vector<Vec3> img = render_linear(RenderContext(*brute, scene, at, scene.camera), "raycast", kSize, kInstantSpp, 2);
    if (k == 0) first = img;
    for (std::size_t p = 0; p < img.size(); ++p) {
      sum[p] += img[p];
      sum_sq[p] += img[p] * img[p];
    }
  }
  const double blurred_ok = blocks_within_noise(blurred, sum, sum_sq, kSize, kSpp), open_ok = blocks_within_noise(first, sum, sum_sq, kSize, kSpp);
  std::printf("blocks within the noise: blurred %.3f, the shutter's open alone %.3f\n", blurred_ok, open_ok);
  EXPECT_GE(blurred_ok, 0.98);
  EXPECT_LT(open_ok, 0.9);
}

// Every render mode of a blurred frame of turning instances is bit-identical on 1, 2 and 3 threads.
TEST(InstancedMotion, EveryModeIsTheSameOnOneTwoAndThreeThreads) {
  const Scene scene = spinning_parts();
  StructureUpdater up(scene, "bvh8", BuildConfig{}, RebuildPolicy{}, {}, Shutter{0.75f, -0.25f});
  up.update(3);
  const ShutterFrames& ends = *up.shutter_frames();
  RenderContext ctx(up.accel(), scene, ends.open(), ends.open_camera());
  ctx.set_motion(*up.motion(), ends.close(), ends.close_camera());
  for (const std::string mode : {"raycast", "whitted", "ao", "path"}) {
    const std::vector<Vec3> one = render_linear(ctx, mode, 24, 3, 1);
    EXPECT_EQ(render_linear(ctx, mode, 24, 3, 2), one) << mode;
    EXPECT_EQ(render_linear(ctx, mode, 24, 3, 3), one) << mode;
  }
}

}  // namespace
}  // namespace atracer::test
