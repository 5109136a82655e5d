// Scenes whose topology changes (Scene::topologies): an OBJ sequence whose
// frames have other faces, more vertices or fewer. Each frame gets its own
// triangles; every structure, updated frame by frame, rebuilds where they
// change (reason topology), refits between, and answers as brute force on
// that frame; a planned run (MPI chunks, --resume) rebuilds at the same
// frames; and the CLI renders every frame, the same on any thread count.
#include <gtest/gtest.h>

#include <cmath>
#include <sstream>

#include "atracer/accel/accel.h"
#include "atracer/anim/updater.h"
#include "atracer/scene/scene_request.h"
#include "atracer/util/rng.h"
#include "test_util.h"

namespace atracer::test {
namespace {

/// An n x n grid of vertices over [0, 1]^2 at height z (waving with x),
/// two triangles a cell, split along one diagonal or the other.
std::string grid_obj(unsigned n, float z, bool other_diagonal) {
  std::ostringstream o;
  for (unsigned j = 0; j < n; ++j)
    for (unsigned i = 0; i < n; ++i) {
      const float x = float(i) / float(n - 1), y = float(j) / float(n - 1);
      o << "v " << x << " " << y << " " << z + 0.1f * std::sin(6 * x + z) << "\n";
    }
  for (unsigned j = 0; j + 1 < n; ++j)
    for (unsigned i = 0; i + 1 < n; ++i) {
      const unsigned a = j * n + i + 1, b = a + 1, c = a + n, d = c + 1;
      if (other_diagonal) o << "f " << a << " " << b << " " << d << "\nf " << a << " " << d << " " << c << "\n";
      else o << "f " << a << " " << b << " " << c << "\nf " << b << " " << d << " " << c << "\n";
    }
  return o.str();
}

/// Frames 0-1: a 6 x 6 grid; 2: its other diagonals; 3-4: 9 x 9; 5: 4 x 4.
std::string write_sequence(const std::string& dir) {
  const struct { unsigned n; bool other; } frames[] = {{6, false}, {6, false}, {6, true}, {9, false}, {9, false}, {4, false}};
  for (std::size_t f = 0; f < 6; ++f) {
    char name[32];
    std::snprintf(name, sizeof name, "/g_%02zu.obj", f);
    write_text(dir + name, grid_obj(frames[f].n, 0.1f * float(f), frames[f].other));
  }
  return dir + "/g_%02d.obj";
}

Scene load_sequence(const std::string& pattern) {
  SceneRequest r;
  r.path = pattern;
  return load_scene(r);
}

TEST(Topology, EachFrameOfASequenceKeepsItsOwnTriangles) {
  const Scene scene = load_sequence(write_sequence(temp_dir("topology_frames")));
  ASSERT_EQ(scene.frame_count(), 6u);
  ASSERT_EQ(scene.topologies.size(), 6u);
  EXPECT_EQ(scene.topologies[0], scene.topologies[1]) << "the same triangles share a topology";
  EXPECT_NE(scene.topologies[1], scene.topologies[2]) << "other faces";
  EXPECT_EQ(scene.topologies[3], scene.topologies[4]);
  const std::size_t triangles[] = {50, 50, 50, 128, 128, 18}, vertices[] = {36, 36, 36, 81, 81, 16};
  for (std::size_t f = 0; f < 6; ++f) {
    const FrameData frame(scene, f);
    EXPECT_EQ(frame.view().triangle_count(), triangles[f]) << f;
    EXPECT_EQ(frame.view().positions.size(), vertices[f]) << f;
    EXPECT_EQ(frame.view().material_ids.size(), triangles[f]) << f;
  }
  // A sequence of one topology stays without per-frame ones.
  const std::string dir = temp_dir("topology_fixed");
  write_text(dir + "/a_0.obj", grid_obj(5, 0, false));
  write_text(dir + "/a_1.obj", grid_obj(5, 1, false));
  EXPECT_TRUE(load_sequence(dir + "/a_%d.obj").topologies.empty());
}

// A frame range, --animate and --flat take the topologies along: the range
// starts from its first frame's triangles, an animation moves frame 0's
// alone, and --flat drops every frame's normals.
TEST(Topology, FrameRangesAnimationsAndFlatShadingKeepEachFramesTriangles) {
  const std::string pattern = write_sequence(temp_dir("topology_range"));
  SceneRequest r;
  r.path = pattern;
  r.frames = FrameRange{2, 4};
  const Scene range = load_scene(r);
  ASSERT_EQ(range.frame_count(), 3u);
  ASSERT_EQ(range.topologies.size(), 3u);
  EXPECT_EQ(range.triangle_count(), 50u) << "the fields are the range's first frame's";
  const std::size_t triangles[] = {50, 128, 128};
  StructureUpdater updater(range, "bvh", BuildConfig{}, RebuildPolicy::parse("1000"));
  for (std::size_t f = 0; f < 3; ++f) {
    EXPECT_EQ(FrameData(range, f).view().triangle_count(), triangles[f]) << f;
    EXPECT_STREQ(rebuild_reason_name(updater.update(f).reason), f == 0 ? "start" : f == 1 ? "topology" : "") << f;
  }
  r.frames.reset();
  r.animate = AnimationRequest::parse("explode:3");
  const Scene exploded = load_scene(r);
  EXPECT_TRUE(exploded.topologies.empty());
  EXPECT_EQ(FrameData(exploded, 2).view().triangle_count(), 50u);
  // Frames with normals (vn), the second with other faces; --flat.
  const std::string dir = temp_dir("topology_flat");
  write_text(dir + "/n_0.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n");
  write_text(dir + "/n_1.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\nf 2//1 4//1 3//1\n");
  SceneRequest n;
  n.path = dir + "/n_%d.obj";
  EXPECT_FALSE(FrameData(load_scene(n), 1).view().normal_indices.empty());
  n.load.smooth = false;
  const Scene flat = load_scene(n);
  for (std::size_t f = 0; f < 2; ++f) EXPECT_TRUE(FrameData(flat, f).view().normal_indices.empty()) << "--flat, frame " << f;
}

// A frame that cannot be loaded leaves an empty frame behind, not its
// positions under the last frame's triangles.
TEST(Topology, AFrameThatFailsToLoadLeavesNothingHalfLoaded) {
  Scene s = scene_from_triangles({{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}});
  const std::vector<Vec3> good{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, bad{{0, 0, 0}, {1, 0, 0}};
  s.frames = std::make_shared<StoredFrames>(std::vector<std::vector<Vec3>>{good, bad});
  FrameData frame(s, 0);
  EXPECT_EQ(frame.view().triangle_count(), 1u);
  EXPECT_THROW(frame.load(s, 1), Error);
  EXPECT_EQ(frame.view().triangle_count(), 0u);
  EXPECT_TRUE(frame.view().positions.empty());
  frame.load(s, 0);
  EXPECT_EQ(frame.view().triangle_count(), 1u);
}

/// Rays from above the grid towards random points of it, and some across.
std::vector<Ray> grid_rays(std::size_t n, std::uint64_t seed) {
  Rng rng(seed);
  std::vector<Ray> rays;
  for (std::size_t i = 0; i < n; ++i) {
    const Vec3 to{rng.uniform(-0.1f, 1.1f), rng.uniform(-0.1f, 1.1f), rng.uniform(-0.2f, 0.8f)};
    const Vec3 from = i % 4 ? Vec3{rng.uniform(-1, 2), rng.uniform(-1, 2), 3} : Vec3{-2, rng.uniform(0, 1), rng.uniform(0, 0.6f)};
    rays.push_back({from, 0, to - from, kInfinity});
  }
  return rays;
}

/// Ray by ray against brute force on the frame: hit or miss alike, t within 1e-5.
void expect_as_brute_force(const Accel& accel, const SceneView& view, std::size_t frame, const std::string& name) {
  auto brute = make_accel("brute");
  build_structure(*brute, view, BuildConfig{});
  std::size_t hits = 0, bad = 0;
  for (const Ray& ray : grid_rays(300, 7 + frame)) {
    Ray a = ray, b = ray;
    Hit ha, hb;
    const bool got = accel.intersect(a, ha), want = brute->intersect(b, hb);
    hits += want;
    if (got != want || (want && std::fabs(ha.t - hb.t) > 1e-5f * hb.t) || accel.occluded(ray) != want) ++bad;
  }
  EXPECT_EQ(bad, 0u) << name << " frame " << frame;
  EXPECT_GT(hits, 100u) << name << " frame " << frame << ": the rays hit the grid";
}

class TopologyStructure : public ::testing::TestWithParam<std::string> {};

TEST_P(TopologyStructure, RebuildsWhereTheTrianglesChangeAndRefitsBetween) {
  const Scene scene = load_sequence(write_sequence(temp_dir("topology_" + GetParam())));
  StructureUpdater updater(scene, GetParam(), BuildConfig{}, RebuildPolicy::parse("1000"));
  const bool refits = make_accel(GetParam())->supports_refit();
  for (std::size_t f = 0; f < scene.frame_count(); ++f) {
    const UpdateStats s = updater.update(f);
    const bool change = f == 2 || f == 3 || f == 5;
    EXPECT_EQ(s.rebuilt, f == 0 || change || !refits) << f;
    if (refits) {
      EXPECT_STREQ(rebuild_reason_name(s.reason), f == 0 ? "start" : change ? "topology" : "") << f;
    }
    EXPECT_EQ(s.triangles, FrameData(scene, f).view().triangle_count()) << f;
    expect_as_brute_force(updater.accel(), FrameData(scene, f).view(), f, GetParam());
  }
  if (!refits) return;
  // A planned run (a chunk that starts at frame 4, as MPI hands them out)
  // builds frame 3, where the triangles last changed, and refits to 4.
  StructureUpdater planned(scene, GetParam(), BuildConfig{}, RebuildPolicy::parse("1000"));
  planned.plan({0, 1, 2, 3, 4, 5});
  const UpdateStats s = planned.update(4, true);
  EXPECT_FALSE(s.rebuilt);
  expect_as_brute_force(planned.accel(), FrameData(scene, 4).view(), 4, GetParam() + " planned");
  EXPECT_TRUE(planned.update(5).rebuilt) << "topology";
}

INSTANTIATE_TEST_SUITE_P(All, TopologyStructure, ::testing::ValuesIn(accel_names()), structure_param_name);

// The CLI renders every frame of the sequence (-fpb 4: builds at 0 and
// where the triangles change), and the images are the same on 1 and 2 threads.
TEST(Topology, TheCliRendersEveryFrameOnAnyThreadCount) {
  const std::string dir = temp_dir("topology_cli");
  const std::string pattern = write_sequence(dir);
  for (const char* th : {"1", "2"}) {
    const std::string args = std::string(ATRACER_BINARY) + " render --scene " + pattern + " -fpb 4 -res 24x24 -q -save --out " + dir +
                             "/out" + th + " -statsFile " + dir + "/stats" + th + ".csv -th " + th;
    ASSERT_EQ(run_command(args), 0) << args;
  }
  const std::vector<std::string> rows = file_lines(dir + "/stats1.csv");
  ASSERT_EQ(rows.size(), 7u) << "a header and every frame";
  const std::vector<std::string> reasons = csv_column(rows, 19);
  EXPECT_EQ(reasons, (std::vector<std::string>{"start", "", "topology", "topology", "", "topology"}));
  for (std::size_t f = 0; f < 6; ++f) {
    char name[32];
    std::snprintf(name, sizeof name, "/frame_%05zu.png", f);
    EXPECT_EQ(read_text(dir + "/out1" + name), read_text(dir + "/out2" + name)) << f;
  }
}

}  // namespace
}  // namespace atracer::test
