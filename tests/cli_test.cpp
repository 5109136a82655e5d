// The command line: the thesis's flags, long forms, bad values, and real runs
// of the atracer binary (exit codes, PNG frames, the stats file).
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <set>
#include <sstream>

#include "atracer/app/options.h"
#include "atracer/app/render_job.h"
#include "atracer/render/image.h"
#include "test_util.h"

namespace atracer::test {
namespace {

struct RunResult {
  int code;
  std::string output;
};


/// Runs the atracer binary behind a prefix (env changes, xvfb-run, timeout).
RunResult run_atracer_env(const std::string& prefix, const std::string& args) {
  RunResult r;
  r.code = run_command(prefix + " " + std::string(ATRACER_BINARY) + " " + args, &r.output);
  return r;
}

/// Runs the atracer binary with arguments, capturing stdout and stderr together.
RunResult run_atracer(const std::string& args) { return run_atracer_env("", args); }

std::vector<std::string> lines_of(const std::string& path) {
  std::ifstream in(path);
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  return lines;
}

TEST(Options, TheThesisFlagsExactlyAsWritten) {
  const Options o = parse("-scn wooddoll -bn 16 -mlt 4 -th 2 -res 320 240 -fpb 4 -f -save -statsFile s.csv");
  EXPECT_EQ(o.scene_name, "wooddoll");
  EXPECT_EQ(o.build.bins, 16u);
  EXPECT_EQ(o.build.max_leaf, 4u);
  EXPECT_EQ(o.render.threads, 2u);
  EXPECT_EQ(o.render.width, 320u);
  EXPECT_EQ(o.render.height, 240u);
  EXPECT_EQ(o.rebuild_every, 4u);
  EXPECT_TRUE(o.loop);
  EXPECT_TRUE(o.save);
  EXPECT_EQ(o.stats_file, "s.csv");
}

TEST(Options, LongFormsAndDefaults) {
  const Options d = parse("");
  EXPECT_EQ(d.scene_name, "marbles");
  EXPECT_EQ(d.build.bins, 8u);
  EXPECT_EQ(d.build.max_leaf, 16u);
  EXPECT_EQ(d.render.threads, 1u);
  EXPECT_EQ(d.render.width, 512u);
  EXPECT_EQ(d.rebuild_every, 1u);
  const Options o = parse("render --scn hand --bins=32 --max-leaf 8 --threads=3 --res=640x480 --rebuild-every 2 "
                          "--loop --save --stats-file=x.json --structure bvh --frames 7:7 --out o");
  EXPECT_EQ(o.scene_name, "hand");
  EXPECT_EQ(o.build.bins, 32u);
  EXPECT_EQ(o.build.max_leaf, 8u);
  EXPECT_EQ(o.render.threads, 3u);
  EXPECT_EQ(o.render.width, 640u);
  EXPECT_EQ(o.render.height, 480u);
  EXPECT_EQ(o.rebuild_every, 2u);
  EXPECT_TRUE(o.loop && o.save);
  EXPECT_EQ(o.stats_file, "x.json");
  ASSERT_TRUE(o.frames.has_value());
  EXPECT_EQ(o.frames->first, 7u);
  EXPECT_EQ(o.out_dir, "o");
  EXPECT_EQ(d.build.split, FourWaySplit::wide);
  EXPECT_EQ(parse("--split wide").build.split, FourWaySplit::wide);
  EXPECT_EQ(parse("--split visit").build.split, FourWaySplit::visit);
  EXPECT_EQ(parse("--split optimal").build.split, FourWaySplit::optimal);
  EXPECT_EQ(parse("--split=interval").build.split, FourWaySplit::interval);
  EXPECT_EQ(parse("--split thesis").build.split, FourWaySplit::thesis);
  EXPECT_EQ(parse("--split binary").build.split, FourWaySplit::binary);
  EXPECT_EQ(parse("--scene a/b.obj").scene_path, "a/b.obj");
  EXPECT_EQ(parse("info").command, "info");
  EXPECT_EQ(parse("--help").command, "help");
}

TEST(Options, InvalidValuesAreUsageErrors) {
  for (const char* bad : {"-res 0 0", "-res 512", "-th -1", "-th 0", "-bn 1", "-mlt 0", "-mlt -3", "-fpb 0",
                          "--structure octree", "--frames 3:1", "--frames x", "-scn", "--bogus", "stray",
                          "-scn a --scene b.obj", "--render magic", "--sah-intersect-cost -1", "-th 2x", "--split best"})
    EXPECT_THROW(parse(bad), UsageError) << bad;
}

TEST(Binary, HelpListsAndVersion) {
  const RunResult help = run_atracer("--help");
  EXPECT_EQ(help.code, 0);
  for (const char* flag : {"-scn", "-bn", "-mlt", "-th", "-res", "-fpb", "-f,", "-save", "-statsFile", "--scene",
                           "--structure", "--frames", "--out"})
    EXPECT_NE(help.output.find(flag), std::string::npos) << flag;
  EXPECT_NE(run_atracer("--list-structures").output.find("bvh"), std::string::npos);
  EXPECT_NE(run_atracer("--list-scenes").output.find("marbles"), std::string::npos);
  EXPECT_EQ(run_atracer("--version").code, 0);
}

TEST(Binary, BadValuesGiveOneLineAndNonZeroExit) {
  for (const char* bad : {"-res 0 0", "-th -2", "--structure octree", "-mlt -1", "--frames 9:2"}) {
    const RunResult r = run_atracer(bad);
    EXPECT_EQ(r.code, 2) << bad;
    EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << bad << ": " << r.output;
  }
  const RunResult unknown_scene = run_atracer("-scn no-such-scene -q");
  EXPECT_EQ(unknown_scene.code, 1);
  EXPECT_NE(unknown_scene.output.find("unknown scene 'no-such-scene'"), std::string::npos);
  const RunResult missing = run_atracer("--scene /nonexistent/x.obj -q");
  EXPECT_EQ(missing.code, 1);
  EXPECT_NE(missing.output.find("/nonexistent/x.obj"), std::string::npos);
  const RunResult out_of_range = run_atracer("-scn marbles --frames 100:200 -q");
  EXPECT_EQ(out_of_range.code, 1);
  EXPECT_NE(out_of_range.output.find("outside the scene's frames"), std::string::npos);
}

TEST(Binary, RendersFramesAndStatsWithRefitBetweenRebuilds) {
  const std::string dir = temp_dir("cli_render");
  const RunResult r = run_atracer("-scn marbles --frames 0:6 -res 64 48 -th 2 -fpb 3 -save --out " + dir + " -statsFile " +
                            dir + "/stats.csv");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("frame 7/7"), std::string::npos) << "progress is shown";
  for (int f = 0; f <= 6; ++f) {
    char name[32];
    std::snprintf(name, sizeof name, "/frame_%05d.png", f);
    EXPECT_TRUE(std::filesystem::exists(dir + name)) << name;
  }
  const auto lines = lines_of(dir + "/stats.csv");
  ASSERT_EQ(lines.size(), 8u) << "header and one row a frame";
  EXPECT_EQ(lines[0].rfind("frame,update,update_ms,render_ms,rays,nodes_visited,tris_tested,", 0), 0u);
  const char* expected[] = {"build", "refit", "refit", "build", "refit", "refit", "build"};
  for (int f = 0; f <= 6; ++f)
    EXPECT_EQ(lines[f + 1].rfind(std::to_string(f) + "," + expected[f] + ",", 0), 0u) << lines[f + 1];
}

TEST(Binary, FrameRangeSevenSevenRendersTheEighthFrameAlone) {
  const std::string dir = temp_dir("cli_77");
  const RunResult r = run_atracer("-scn marbles --frames 7:7 -res 32 32 -save -q --out " + dir + " -statsFile " + dir +
                            "/s.jsonl");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(std::filesystem::exists(dir + "/frame_00007.png"));
  EXPECT_EQ(std::distance(std::filesystem::directory_iterator(dir), std::filesystem::directory_iterator{}), 2);
  const auto lines = lines_of(dir + "/s.jsonl");
  ASSERT_EQ(lines.size(), 1u);
  EXPECT_EQ(lines[0].rfind("{\"frame\":7,\"update\":\"build\"", 0), 0u) << lines[0];
}

TEST(Binary, InfoDescribesSceneAndStructure) {
  const RunResult r = run_atracer("info -scn random");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("triangles 10000"), std::string::npos);
  EXPECT_NE(r.output.find("32-byte nodes"), std::string::npos);
  EXPECT_NE(r.output.find("shading flat"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("triangle test Moeller-Trumbore"), std::string::npos) << r.output;
  const RunResult w = run_atracer("info -scn random --watertight --smooth");
  ASSERT_EQ(w.code, 0) << w.output;
  EXPECT_NE(w.output.find("shading smooth (normals recomputed every frame)"), std::string::npos) << w.output;
  EXPECT_NE(w.output.find("triangle test watertight"), std::string::npos) << w.output;
}

TEST(Binary, WooddollFromThePathWithAPattern) {
  ATRACER_REQUIRE_SHARED_SCENES();
  const std::string dir = temp_dir("cli_wd");
  const RunResult r = run_atracer("--scene " + shared_scenes() + "/wooddoll/wooddoll_%02d.obj --frames 0:2 -res 32 32 -q "
                            "-statsFile " + dir + "/s.csv");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("wooddoll.mtl"), std::string::npos) << "the missing .mtl is a warning";
  EXPECT_EQ(lines_of(dir + "/s.csv").size(), 4u);
}

TEST(Viewer, WithoutADisplayItSaysSoAndExitsNonZero) {
  const RunResult r = run_atracer_env("env -u DISPLAY -u WAYLAND_DISPLAY -u SDL_VIDEODRIVER", "-f -scn marbles -res 32 32");
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_NE(r.output.find("the viewer needs a display"), std::string::npos) << r.output;
}

TEST(Viewer, PlaysSwitchesStructureOnAKeyAndShowsTheSceneUnderXvfb) {
  // xvfb-run comes with scripts/setup.sh (package xvfb).
  ASSERT_EQ(std::system("command -v xvfb-run > /dev/null"), 0) << "xvfb-run is missing: run scripts/setup.sh";
  const std::string dir = temp_dir("viewer");
  const std::string script = "wait 3; screenshot " + dir + "/before.png; key tab; wait 4; key m; wait 4; screenshot " +
                             dir + "/after.png; quit";
  // Under ASan, leak checking is off for this one process (every other check
  // stays on): SDL2 loads the X11 and D-Bus client libraries with dlopen and
  // unloads them in SDL_Quit; they keep a few blocks (1 KiB of libdbus message
  // buffer, two 56-byte X11 blocks) for the life of the process by design, and
  // once unloaded LSan cannot name their module, so no suppression can match.
  const std::string env = kSanitized ? "ASAN_OPTIONS=${ASAN_OPTIONS}:detect_leaks=0 " : "";
  const RunResult r = run_atracer_env(env + "timeout 120 xvfb-run -a",
                                      "view -scn marbles -res 160 120 -th 2 --view-script '" + script + "'");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("| bvh | raycast | frame 1/60"), std::string::npos) << "plays from frame 1 with the default structure";
  EXPECT_NE(r.output.find("frame 3/60"), std::string::npos) << "and on through the animation";
  EXPECT_NE(r.output.find("structure -> sbvh"), std::string::npos) << "Tab switched the structure";
  EXPECT_NE(r.output.find("| sbvh | whitted |"), std::string::npos) << "frames rendered with the new structure and mode";
  for (const char* shot : {"/before.png", "/after.png"}) {
    const Image img = read_image(dir + shot);
    ASSERT_EQ(img.width, 160u);
    std::set<std::uint32_t> colours;
    for (std::size_t i = 0; i < img.rgb.size(); i += 3)
      colours.insert(static_cast<std::uint32_t>(img.rgb[i]) << 16 | static_cast<std::uint32_t>(img.rgb[i + 1]) << 8 | img.rgb[i + 2]);
    EXPECT_GT(colours.size(), 50u) << shot << ": the window shows the shaded scene, not a blank";
  }
}

TEST(Viewer, AStepBackAndAWrapBuildThroughTheAnimationLayer) {
  // The viewer updates through StructureUpdater: it refitted across a step back
  // (LEFT) and across the wrap from the last frame to the first.
  ASSERT_EQ(std::system("command -v xvfb-run > /dev/null"), 0) << "xvfb-run is missing: run scripts/setup.sh";
  const std::string env = kSanitized ? "ASAN_OPTIONS=${ASAN_OPTIONS}:detect_leaks=0 " : "";
  const RunResult r = run_atracer_env(env + "timeout 120 xvfb-run -a",
                                      "view -scn marbles --frames 0:2 -res 48 32 -fpb 100 --view-script "
                                      "'wait 5; key space; wait 1; key left; wait 1; key left; wait 1; quit'");
  ASSERT_EQ(r.code, 0) << r.output;
  std::vector<std::string> titles;
  std::istringstream in(r.output);
  for (std::string line; std::getline(in, line);)
    if (line.rfind("atracer: ", 0) == 0 && line.find(" | frame ") != std::string::npos) titles.push_back(line);
  ASSERT_GE(titles.size(), 6u) << r.output;
  EXPECT_NE(titles[0].find("frame 1/3"), std::string::npos) << titles[0];
  EXPECT_NE(titles[0].find("build (start)"), std::string::npos) << titles[0];
  EXPECT_NE(titles[1].find("refit"), std::string::npos) << titles[1];
  EXPECT_NE(titles[2].find("refit"), std::string::npos) << titles[2];
  EXPECT_NE(titles[3].find("frame 1/3"), std::string::npos) << titles[3];
  EXPECT_NE(titles[3].find("build (gap)"), std::string::npos) << "the wrap to frame 0 builds: " << titles[3];
  // Paused, the render thread may already be one frame ahead of the window, so
  // the first LEFT can land on the frame after the tree's; the second steps back.
  EXPECT_NE(titles.back().find("frame 1/3"), std::string::npos) << titles.back();
  EXPECT_NE(titles.back().find("build (gap)"), std::string::npos) << "the step back builds: " << titles.back();
}

TEST(RenderJob, StatsRowsAreFlushedPerFrame) {
  // A stop request before the first frame leaves an existing stats file as it
  // was (it is replaced when the first row is ready); a finished run has one row a frame.
  const std::string dir = temp_dir("job_stop");
  Options o = parse("-scn marbles -res 16 16 -q -statsFile " + dir + "/s.csv");
  write_text(dir + "/s.csv", "an earlier run's rows\n");
  std::atomic<bool> stop{false};
  std::ostringstream log;
  stop = true;
  EXPECT_EQ(run_render(o, log, &stop), 0u);
  EXPECT_EQ(lines_of(dir + "/s.csv"), std::vector<std::string>{"an earlier run's rows"});
  o.frames = FrameRange{0, 2};
  stop = false;
  EXPECT_EQ(run_render(o, log, &stop), 3u);
  EXPECT_EQ(lines_of(dir + "/s.csv").size(), 4u);
}

}  // namespace
}  // namespace atracer::test
