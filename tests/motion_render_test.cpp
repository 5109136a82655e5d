// Motion-blurred rendering (issue 47): a frame rendered with the shutter
// open is the time integral of instant frames, images do not depend on the
// thread count, every render mode and structure renders it, and the CLI's
// flags are checked.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "atracer/accel/motion_accel.h"
#include "atracer/anim/shutter.h"
#include "atracer/anim/updater.h"
#include "atracer/core/motion.h"
#include "atracer/render/integrators.h"
#include "atracer/render/renderer.h"
#include "atracer/scene/forest.h"
#include "atracer/scene/procedural.h"
#include "atracer/scene/scene_request.h"
#include "motion_util.h"
#include "test_util.h"

namespace atracer::test {
namespace {

/// An exploding icosphere above a floor: a shadow, and motion across the image.
Scene exploding_scene() {
  Scene s = make_explode(make_closed_mesh("icosphere", 2), 4, 3);
  // A floor quad below, static: its own vertices in every frame.
  std::vector<std::vector<Vec3>> all;
  for (std::size_t f = 0; f < s.frame_count(); ++f) {
    std::vector<Vec3> p;
    s.frames->positions(f, p);
    for (const Vec3 v : {Vec3{-4, -2, -4}, Vec3{4, -2, -4}, Vec3{4, -2, 4}, Vec3{-4, -2, 4}}) p.push_back(v);
    all.push_back(std::move(p));
  }
  const auto base = static_cast<std::uint32_t>(s.vertex_count);
  for (const std::uint32_t i : {0u, 1u, 2u, 0u, 2u, 3u}) s.indices.push_back(base + i);
  s.material_ids.push_back(0);
  s.material_ids.push_back(0);
  s.vertex_count += 4;
  s.frames = std::make_shared<StoredFrames>(std::move(all));
  s.normal_indices.clear();
  s.smooth = false;
  s.camera = Camera{{0.5f, 1.5f, 6.0f}, {0, -0.5f, 0}, {0, 1, 0}, 45.0f};
  s.light.position = {2, 6, 4};
  return s;
}

TEST(MotionRender, ABlurredFrameIsTheMeanOfInstantFramesAtItsTimes) {
  const Scene scene = exploding_scene();
  const FrameData open(scene, 2), close(scene, 3);
  constexpr unsigned kSize = 32, kSpp = 64;
  auto mb = make_motion_accel("bvh8");
  mb->build_motion(open.view(), close.view(), BuildConfig{});
  RenderContext ctx(*mb, scene, open.view(), scene.camera);
  ctx.set_motion(*mb, close.view(), scene.camera);
  const std::vector<Vec3> blurred = render_linear(ctx, "raycast", kSize, kSpp, 2);
  // The reference: 64 instant frames at the strata's midpoints, each the mesh
  // lerped to its time, traced by brute force.
  std::vector<Vec3> sum(kSize * kSize), sum_sq(kSize * kSize), first;
  for (unsigned k = 0; k < kSpp; ++k) {
    const float t = (static_cast<float>(k) + 0.5f) / kSpp;
    std::vector<Vec3> pos(open.view().positions.size());
    for (std::size_t i = 0; i < pos.size(); ++i) pos[i] = lerp_point(open.view().positions[i], close.view().positions[i], t);
    SceneView at = open.view();
    at.positions = pos;
    auto brute = make_accel("brute");
    brute->build(at, BuildConfig{});
    const std::vector<Vec3> img = render_linear(RenderContext(*brute, scene, at, scene.camera), "raycast", kSize, 1, 2);
    if (k == 0) first = img;
    for (std::size_t p = 0; p < img.size(); ++p) {
      sum[p] += img[p];
      sum_sq[p] += img[p] * img[p];
    }
  }
  auto blocks_within = [&](const std::vector<Vec3>& img) { return blocks_within_noise(img, sum, sum_sq, kSize, kSpp); };
  const double blurred_ok = blocks_within(blurred), open_ok = blocks_within(first);
  std::printf("blocks within the noise: blurred %.3f, the shutter's open alone %.3f\n", blurred_ok, open_ok);
  EXPECT_GE(blurred_ok, 0.98);
  // The check can fail: the unblurred frame at the shutter's open is far from it.
  EXPECT_LT(open_ok, 0.9);
}

TEST(MotionRender, EveryModeIsTheSameOnOneTwoAndThreeThreads) {
  const Scene scene = exploding_scene();
  const FrameData open(scene, 1), close(scene, 2);
  auto mb = make_motion_accel("bvh8");
  mb->build_motion(open.view(), close.view(), BuildConfig{});
  Camera moved = scene.camera;
  moved.eye = moved.eye + Vec3{0.5f, 0, 0};
  RenderContext ctx(*mb, scene, open.view(), scene.camera);
  ctx.set_motion(*mb, close.view(), moved);  // the camera moves too
  for (const std::string mode : {"raycast", "whitted", "ao", "path"}) {
    const std::vector<Vec3> one = render_linear(ctx, mode, 24, 3, 1);
    EXPECT_EQ(render_linear(ctx, mode, 24, 3, 2), one) << mode;
    EXPECT_EQ(render_linear(ctx, mode, 24, 3, 3), one) << mode;
  }
}

TEST(MotionRender, BruteAndBvh8RenderTheSameBlurredFrame) {
  const Scene scene = exploding_scene();
  const FrameData open(scene, 2), close(scene, 3);
  std::vector<Vec3> want;
  for (const std::string name : {"brute", "bvh8"}) {
    auto mb = make_motion_accel(name);
    mb->build_motion(open.view(), close.view(), BuildConfig{});
    RenderContext ctx(*mb, scene, open.view(), scene.camera);
    ctx.set_motion(*mb, close.view(), scene.camera);
    const std::vector<Vec3> img = render_linear(ctx, "whitted", 24, 4, 2);
    if (want.empty()) want = img;
    else EXPECT_EQ(img, want) << name;
  }
}

TEST(MotionRender, ShutterFramesLieBetweenFramesAndStopAtTheLast) {
  const Scene scene = exploding_scene();
  const FrameData f1(scene, 1), f2(scene, 2), f3(scene, 3);
  ShutterFrames half(Shutter{0.5f, 0.25f});
  half.load(scene, 1);  // opens at 1.25, closes at 1.75
  for (std::size_t i = 0; i < f1.view().positions.size(); i += 7) {
    EXPECT_EQ(half.open().positions[i], lerp_point(f1.view().positions[i], f2.view().positions[i], 0.25f));
    EXPECT_EQ(half.close().positions[i], lerp_point(f1.view().positions[i], f2.view().positions[i], 0.75f));
  }
  ShutterFrames whole(Shutter{1.0f, 0.0f});
  whole.load(scene, 3);  // the last frame: it does not move
  EXPECT_TRUE(std::equal(whole.open().positions.begin(), whole.open().positions.end(), f3.view().positions.begin()));
  EXPECT_TRUE(std::equal(whole.close().positions.begin(), whole.close().positions.end(), f3.view().positions.begin()));
  whole.load(scene, 1);  // frame 1 to frame 2, exactly
  EXPECT_TRUE(std::equal(whole.close().positions.begin(), whole.close().positions.end(), f2.view().positions.begin()));
  expect_error([] { Shutter{1.5f, 0}.validate(); }, {"--shutter", "[0, 1]"});
  expect_error([] { Shutter{0.5f, -2}.validate(); }, {"--shutter-offset", "[-1, 1]"});
}

TEST(MotionRender, TheUpdaterBuildsAndRefitsBothEnds) {
  const Scene scene = exploding_scene();
  RebuildPolicy every2;
  every2.every = 2;
  StructureUpdater u(scene, "bvh8", BuildConfig{}, every2, {}, Shutter{1.0f, 0.0f});
  ASSERT_NE(u.motion(), nullptr);
  const FrameData f1(scene, 1), f2(scene, 2);
  for (std::size_t f = 0; f < 3; ++f) (void)u.update(f);  // frame 2 is built, then refitted from 1: both checked
  for (const std::size_t f : {1u, 2u}) {
    (void)u.update(f, f == 1);
    const FrameData a(scene, f), b(scene, f + 1);
    auto ref = make_motion_accel("brute");
    ref->build_motion(a.view(), b.view(), BuildConfig{});
    Rng rng(f);
    for (int i = 0; i < 500; ++i) {
      Ray r{{rng.uniform(-3, 3), rng.uniform(-3, 3), 6}, 0, {rng.uniform(-0.3f, 0.3f), rng.uniform(-0.3f, 0.3f), -1}, kInfinity};
      const float t = rng.uniform();
      Ray r2 = r;
      Hit h1, h2;
      ASSERT_EQ(u.motion()->intersect_at(r, t, h1), ref->intersect_at(r2, t, h2));
      ASSERT_EQ(h1.t, h2.t);
    }
  }
  // Two-level motion blur is not built yet: a scene of instances alone is refused.
  const Scene forest = make_forest(make_random_triangles(20, 1), ForestParams{5, 3, 1});
  expect_error([&] { StructureUpdater(forest, "bvh8", BuildConfig{}, RebuildPolicy{}, {}, Shutter{1.0f, 0.0f}); },
               {"--shutter", "instances", "--flatten"});
}

TEST(MotionRender, TheCliTakesTheShutterAndRefusesWhatCannotBlur) {
  const std::string dir = temp_dir("motion_cli");
  std::string out;
  ASSERT_EQ(run_command(std::string(ATRACER_BINARY) + " render --animate explode:4 -scn marbles --shutter 1 --spp 2 -res 16 16 -save -q --out " +
                            dir + " -statsFile " + dir + "/s.csv 2>&1",
                        &out),
            0)
      << out;
  EXPECT_EQ(file_lines(dir + "/s.csv").size(), 5u);
  // --frames 1:1 blurs frame 1 towards frame 2 as the whole run does (the frame after the range is kept, not rendered).
  ASSERT_EQ(run_command(std::string(ATRACER_BINARY) + " render --animate explode:4 -scn marbles --shutter 1 --spp 2 -res 16 16 -save -q --frames 1:1 --out " +
                            dir + "/one -statsFile " + dir + "/one.csv 2>&1",
                        &out),
            0)
      << out;
  EXPECT_EQ(file_lines(dir + "/one.csv").size(), 2u);
  EXPECT_EQ(read_text(dir + "/one/frame_00001.png"), read_text(dir + "/frame_00001.png"));
  EXPECT_FALSE(std::filesystem::exists(dir + "/one/frame_00002.png"));
  for (const auto& [flags, fragment] : std::vector<std::pair<std::string, std::string>>{
           {"--shutter 1 --structure sbih", "no motion blur"},
           {"--shutter 2", "[0, 1]"},
           {"--shutter-offset 0.5", "with --shutter"},
           {"--shutter 0.5 --shutter-offset 3", "[-1, 1]"},
           {"--shutter 1 -fpb auto --async-rebuild ready", "--async-rebuild"},
           {"--shutter 1 --shutter-offset -0.5 --frames 0:1", "--frames with --shutter"},
           {"--shutter 0.5 --shutter-offset 0.75 --frames 0:1", "--frames with --shutter"},
           {"--shutter 1 -f", "the viewer"}}) {
    ASSERT_EQ(run_command(std::string(ATRACER_BINARY) + " render -scn marbles -res 8 8 -q " + flags + " 2>&1", &out), 2)
        << flags << ": " << out;
    EXPECT_NE(out.find(fragment), std::string::npos) << flags << ": " << out;
  }
}

}  // namespace
}  // namespace atracer::test

namespace atracer::test {
namespace {

/// A quad that moves from z = 0 (frame 0) to z = 1 (frame 1): a ray down -z
/// from z = 10 at time t meets it at t_hit = 10 - t.
std::string moving_quad(const std::string& dir) {
  for (int f = 0; f < 2; ++f)
    write_text(dir + "/q_" + std::to_string(f) + ".obj", "v -1 -1 Z\nv 1 -1 Z\nv 1 1 Z\nv -1 1 Z\nf 1 2 3\nf 1 3 4\n");
  for (int f = 0; f < 2; ++f) {
    std::string t = read_text(dir + "/q_" + std::to_string(f) + ".obj");
    for (auto at = t.find('Z'); at != std::string::npos; at = t.find('Z')) t.replace(at, 1, std::to_string(f));
    write_text(dir + "/q_" + std::to_string(f) + ".obj", t);
  }
  return dir + "/q_%d.obj";
}

TEST(MotionRender, AShutterAcrossAChangeOfTopologyDoesNotMove) {
  const std::string dir = temp_dir("motion_topology");
  const std::string quad = "v 0 0 Z\nv 1 0 Z\nv 0 1 Z\nv 1 1 Z\nf 1 2 3\nf 2 4 3\n";
  const std::string five = "v 0 0 Z\nv 1 0 Z\nv 0 1 Z\nv 1 1 Z\nv 2 0 Z\nf 1 2 3\nf 2 4 3\nf 2 5 4\n";
  const std::string frames[] = {quad, quad, five, five};
  for (int f = 0; f < 4; ++f) {
    std::string text = frames[f];
    for (auto at = text.find('Z'); at != std::string::npos; at = text.find('Z')) text.replace(at, 1, std::to_string(0.1 * f));
    write_text(dir + "/t_" + std::to_string(f) + ".obj", text);
  }
  SceneRequest r;
  r.path = dir + "/t_%d.obj";
  const Scene scene = load_scene(r);
  ASSERT_EQ(scene.frame_count(), 4u);
  const FrameData f1(scene, 1), f2(scene, 2);
  ShutterFrames centred(Shutter{1.0f, -0.5f});
  centred.load(scene, 2);  // 1.5 to 2.5: its open lies across the change at frame 2
  for (const SceneView& v : {centred.open(), centred.close()})
    EXPECT_TRUE(std::equal(v.positions.begin(), v.positions.end(), f2.view().positions.begin(), f2.view().positions.end()));
  centred.load(scene, 3);  // 2.5 to the last frame, clamped: within one topology, so it moves
  EXPECT_NE(centred.open().positions[0], centred.close().positions[0]);
  ShutterFrames whole(Shutter{1.0f, 0.0f});
  whole.load(scene, 1);  // 1 to 2 crosses it too
  EXPECT_TRUE(std::equal(whole.close().positions.begin(), whole.close().positions.end(), f1.view().positions.begin(),
                         f1.view().positions.end()));
}

TEST(MotionQuery, RaysWithTimesMeetTheMeshWhereItIsThen) {
  const std::string dir = temp_dir("motion_query");
  const std::string scene = moving_quad(dir);
  // Text: the 7th number is the time (no interval), the 9th after tmin tmax; a line of 6 is at time 0.
  write_text(dir + "/r.txt", "0.1 0.2 10 0 0 -1 0.25\n0.1 0.2 10 0 0 -1 0 100 0.75\n0.1 0.2 10 0 0 -1\n0.1 0.2 10 0 0 -1 0 9.4 0.5\n");
  std::string out;
  ASSERT_EQ(run_command(std::string(ATRACER_BINARY) + " query --shutter 1 --scene " + scene + " --rays " + dir + "/r.txt --hits " + dir + "/h.txt", &out), 0) << out;
  const std::vector<std::string> hits = file_lines(dir + "/h.txt");
  ASSERT_EQ(hits.size(), 4u);
  const float want[] = {9.75f, 9.25f, 10.0f};
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(std::stof(hits[static_cast<std::size_t>(i)]), want[i], 1e-5f) << hits[static_cast<std::size_t>(i)];
  EXPECT_EQ(hits[3], "miss");  // tmax 9.4 stops short of the quad at 9.5
  // Binary: ATRAYS2, nine floats a ray.
  std::string bin = "ATRAYS2";
  bin.push_back('\0');
  const std::uint64_t n = 2;
  bin.append(reinterpret_cast<const char*>(&n), 8);
  for (const float t : {0.0f, 0.5f})
    for (const float f : {0.1f, 0.2f, 10.0f, 0.0f, 0.0f, -1.0f, 0.0f, kInfinity, t}) bin.append(reinterpret_cast<const char*>(&f), 4);
  write_text(dir + "/r.bin", bin);
  ASSERT_EQ(run_command(std::string(ATRACER_BINARY) + " query --shutter 1 --binary --scene " + scene + " --rays " + dir +
                            "/r.bin --hits " + dir + "/h.bin", &out), 0) << out;
  const std::string h = read_text(dir + "/h.bin");
  ASSERT_EQ(h.size(), 16u + 2 * 16u);
  for (int i = 0; i < 2; ++i) {
    float t = 0;
    std::memcpy(&t, h.data() + 16 + 16 * i, 4);
    EXPECT_NEAR(t, 10.0f - 0.5f * static_cast<float>(i), 1e-5f) << "binary ray " << i;  // times 0 and 0.5
  }
  // A time without --shutter, or outside [0, 1], names the line.
  write_text(dir + "/bad.txt", "0 0 10 0 0 -1\n0 0 10 0 0 -1 0.5\n");
  EXPECT_EQ(run_command(std::string(ATRACER_BINARY) + " query --scene " + scene + " --rays " + dir + "/bad.txt", &out), 1);
  EXPECT_NE(out.find("bad.txt:2"), std::string::npos) << out;
  EXPECT_NE(out.find("--shutter"), std::string::npos) << out;
  write_text(dir + "/late.txt", "0 0 10 0 0 -1 1.5\n");
  EXPECT_EQ(run_command(std::string(ATRACER_BINARY) + " query --shutter 1 --scene " + scene + " --rays " + dir + "/late.txt", &out), 1);
  EXPECT_NE(out.find("late.txt:1"), std::string::npos) << out;
  EXPECT_NE(out.find("[0, 1]"), std::string::npos) << out;
}

TEST(MotionBench, MotionBlurRunWritesItsTables) {
  const std::string dir = temp_dir("motion_bench");
  std::string out;
  ASSERT_EQ(run_command(std::string(ATRACER_BINARY) + " bench --motion-blur --scenes marbles --res 16 --reps 1 --threads 1 --out " + dir, &out), 0)
      << out;
  const std::string md = read_text(dir + "/bench-motion-blur.md");
  for (const char* s : {"Motion blur, primary Mrays/s", "Motion blur, shadow Mrays/s", "Motion blur, diffuse Mrays/s", "sub-frames"})
    EXPECT_NE(md.find(s), std::string::npos) << s;
  const std::string json = read_text(dir + "/bench-motion-blur.json");
  for (const char* s : {"mblur_primary_mrays", "mblur_shadow_mrays", "mblur_diffuse_mrays", "mblur_frame_ms", "\"motion_blur\": true"})
    EXPECT_NE(json.find(s), std::string::npos) << s;
  EXPECT_NE(run_command(std::string(ATRACER_BINARY) + " bench --motion-blur --structures sbih --out " + dir, &out), 0);
  EXPECT_NE(out.find("no motion blur"), std::string::npos) << out;
}

}  // namespace
}  // namespace atracer::test
