// `atracer render` on real MPI ranks: mpirun -np 3 of the atracer binary
// (oversubscribed on this 2-core machine, --allow-run-as-root as CI runs as
// root), compared with one process. Built only when Open MPI is found.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <set>
#include <sstream>

#include "atracer/app/stats_writer.h"
#include "atracer/render/image.h"
#include "test_util.h"

namespace fs = std::filesystem;

namespace atracer::test {
namespace {

struct Outcome {
  int code;
  std::string output;
};

std::string mpirun(unsigned ranks) {
  return std::string(ATRACER_MPIEXEC) + " --oversubscribe" + (::geteuid() == 0 ? " --allow-run-as-root" : "") +
         " -np " + std::to_string(ranks) + " ";
}

Outcome atracer(const std::string& args) {
  Outcome r;
  r.code = run_command("ATRACER_SCENE_ROOT=" + shared_scenes() + " " + std::string(ATRACER_BINARY) + " " + args, &r.output);
  return r;
}

/// `mpirun -np ranks` of a shell command in which $A is the atracer binary (so a rank can be singled out).
Outcome on_ranks(unsigned ranks, const std::string& script) {
  Outcome r;
  r.code = run_command("ATRACER_SCENE_ROOT=" + shared_scenes() + " A=" + std::string(ATRACER_BINARY) + " " + mpirun(ranks) +
                           "sh -c '" + script + "'",
                       &r.output);
  return r;
}

std::string png(const std::string& dir, int frame) {
  char name[32];
  std::snprintf(name, sizeof name, "/frame_%05d.png", frame);
  return dir + name;
}

std::size_t count_substr(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (auto at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

constexpr int kWooddollFrames = 29;
// -fpb 3: chunks must hold whole rebuild periods for the build/refit pattern to match one process.
const std::string kJob = "render -scn wooddoll -res 64 48 -fpb 3 -save";

class Mpi : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if (!have_shared_scenes()) return;
    dir_ = temp_dir("mpi");
    const Outcome one = atracer(kJob + " -q --out " + dir_ + "/one -statsFile " + dir_ + "/one.csv");
    ASSERT_EQ(one.code, 0) << one.output;
  }
  void SetUp() override {
    if (!have_shared_scenes()) GTEST_SKIP() << "the shared scenes (" << shared_scenes() << ") are absent";
  }
  static std::string dir_;
};
std::string Mpi::dir_;

TEST_F(Mpi, ThreeRanksRenderTheFramesOfOneProcessWithOneStatsFileInFrameOrder) {
  const Outcome r = on_ranks(3, "exec $A " + kJob + " --out " + dir_ + "/three -statsFile " + dir_ + "/three.csv");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("3 MPI rank(s)"), std::string::npos) << r.output;
  std::set<std::string> ranks;
  for (const char* k : {"[rank 0]", "[rank 1]", "[rank 2]"})
    if (r.output.find(k) != std::string::npos) ranks.insert(k);
  EXPECT_GE(ranks.size(), 2u) << "frames were shared out: " << r.output;
  for (int f = 0; f < kWooddollFrames; ++f) {
    const std::string a = read_text(png(dir_ + "/one", f));
    ASSERT_FALSE(a.empty());
    EXPECT_EQ(a, read_text(png(dir_ + "/three", f))) << "frame " << f;
  }
  EXPECT_EQ(std::distance(fs::directory_iterator(dir_ + "/three"), fs::directory_iterator{}), kWooddollFrames);
  const auto one = file_lines(dir_ + "/one.csv"), three = file_lines(dir_ + "/three.csv");
  ASSERT_EQ(three.size(), kWooddollFrames + 1u);
  EXPECT_EQ(three[0], one[0]);
  EXPECT_EQ(csv_column(three, 0), csv_column(one, 0)) << "every row, in frame order";
  EXPECT_EQ(csv_column(three, 1), csv_column(one, 1)) << "the same builds and refits (-fpb 3)";
  EXPECT_EQ(csv_column(three, 4), csv_column(one, 4)) << "the same rays";
}

TEST_F(Mpi, TiledAmbientOcclusionFrameIsTheOneProcessFrame) {
  const std::string frame = "render -scn wooddoll --frames 12:12 -res 130 100 --render ao --ao-samples 8 -save --exr";
  ASSERT_EQ(atracer(frame + " -q --out " + dir_ + "/ao1").code, 0);
  const Outcome r = on_ranks(3, "exec $A " + frame + " --distribute tiles --out " + dir_ + "/ao3");
  ASSERT_EQ(r.code, 0) << r.output;
  for (const char* f : {"/frame_00012.png", "/frame_00012.exr"}) {
    const std::string a = read_text(dir_ + "/ao1" + f);
    ASSERT_FALSE(a.empty()) << f;
    EXPECT_EQ(a, read_text(dir_ + "/ao3" + f)) << f;
  }
}

TEST_F(Mpi, ResumeRendersExactlyTheDeletedFrames) {
  const std::string out = dir_ + "/resume";
  fs::create_directories(out);
  for (int f = 0; f < kWooddollFrames; ++f) fs::copy_file(png(dir_ + "/one", f), png(out, f));
  for (int f : {0, 7, 8, 20}) fs::remove(png(out, f));
  const Outcome r = on_ranks(3, "exec $A " + kJob + " --resume --out " + out);
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("25 frame(s) already whole"), std::string::npos) << r.output;
  std::set<std::string> rendered;
  std::istringstream in(r.output);
  for (std::string l; std::getline(in, l);)
    if (l.rfind("frame ", 0) == 0) rendered.insert(l.substr(l.find("(#")));
  std::set<std::string> frames;
  for (const auto& l : rendered) frames.insert(l.substr(0, l.find(')') + 1));
  EXPECT_EQ(frames, (std::set<std::string>{"(#0)", "(#7)", "(#8)", "(#20)"})) << r.output;
  for (int f = 0; f < kWooddollFrames; ++f) EXPECT_EQ(read_text(png(out, f)), read_text(png(dir_ + "/one", f))) << f;
}

TEST_F(Mpi, AKilledRankLeavesWholeFramesAndAReportOfTheMissingOnes) {
  // Rank 1 kills itself (SIGKILL) once three frames are on disk; mpirun then stops the job.
  const std::string out = dir_ + "/killed";
  const std::string job = "render -scn wooddoll -res 96 96 --render ao --ao-samples 96 -save --out " + out +
                          " -statsFile " + dir_ + "/killed.csv";
  fs::create_directories(out);
  const Outcome r = on_ranks(3,
                         "if [ \"$OMPI_COMM_WORLD_RANK\" = 1 ]; then (while [ $(ls " + out +
                             " | grep -c png) -lt 3 ]; do sleep 0.02; done; kill -9 $$) & fi; exec $A " + job);
  EXPECT_NE(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("frame(s) to render missing: "), std::string::npos) << "rank 0 says what is missing: " << r.output;
  EXPECT_NE(r.output.find("--resume"), std::string::npos);
  std::size_t whole = 0;
  for (const auto& e : fs::directory_iterator(out)) {
    if (e.path().extension() != ".png" || e.path().filename().string()[0] == '.') continue;
    const Image img = read_image(e.path().string());  // throws if cut short
    EXPECT_EQ(img.width, 96u);
    ++whole;
  }
  EXPECT_GE(whole, 3u);
  EXPECT_LT(whole, static_cast<std::size_t>(kWooddollFrames)) << "the job was cut short";
  const auto rows = file_lines(dir_ + "/killed.csv");
  const auto frames = csv_column(rows, 0);
  for (std::size_t i = 1; i < frames.size(); ++i) EXPECT_LT(std::stoi(frames[i - 1]), std::stoi(frames[i])) << "in frame order";
  for (std::size_t i = 1; i < rows.size(); ++i) EXPECT_EQ(static_cast<std::size_t>(std::count(rows[i].begin(), rows[i].end(), ',')), kStatsColumns - 1) << rows[i];
  // The restart renders the rest, and the stats file ends with every frame's row.
  const Outcome again = on_ranks(3, "exec $A " + job + " --resume -q");
  ASSERT_EQ(again.code, 0) << again.output;
  EXPECT_EQ(file_lines(dir_ + "/killed.csv").size(), kWooddollFrames + 1u);
  for (int f = 0; f < kWooddollFrames; ++f) EXPECT_EQ(read_image(png(out, f)).height, 96u) << f;
}

TEST_F(Mpi, ABadSceneIsOneErrorFromRankZero) {
  const std::string obj = dir_ + "/bad.obj";
  write_text(obj, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n");
  const Outcome r = on_ranks(3, "exec $A render --scene " + obj + " -res 16 16");
  EXPECT_NE(r.code, 0);
  EXPECT_EQ(count_substr(r.output, "bad.obj:4: vertex index"), 1u) << r.output;
  const Outcome usage = on_ranks(3, "exec $A render --no-such-flag");
  EXPECT_EQ(count_substr(usage.output, "unknown option"), 1u) << usage.output;
  const Outcome viewer = on_ranks(2, "exec $A render -scn marbles -f");
  EXPECT_EQ(count_substr(viewer.output, "do not go with an MPI job"), 1u) << viewer.output;
  // Only rank 2 lacks the scene: rank 0 names the rank.
  const Outcome one = on_ranks(3, "if [ \"$OMPI_COMM_WORLD_RANK\" = 2 ]; then exec $A render --scene " + dir_ +
                                  "/absent.obj -res 16 16; fi; exec $A render -scn marbles --frames 0:0 -res 16 16");
  EXPECT_NE(one.code, 0);
  EXPECT_EQ(count_substr(one.output, "rank 2: "), 1u) << one.output;
  EXPECT_NE(one.output.find("absent.obj"), std::string::npos) << one.output;
}

/// The rows without their timing columns (update_ms, render_ms).
std::vector<std::string> rows_without_timings(const std::vector<std::string>& rows) {
  std::vector<std::string> out;
  for (const std::string& row : rows) {
    std::istringstream in(row);
    std::string cell, kept;
    for (std::size_t k = 0; std::getline(in, cell, ','); ++k)
      if (k != 2 && k != 3) kept += cell + ",";
    out.push_back(kept);
  }
  return out;
}

// -fpb auto (and --async-rebuild N) under MPI: every chunk used to start with a
// build (23 builds on 3 ranks where one process builds 8 times). Now the chunks
// start where one process builds, and build as it did: the stats files are one
// process's but for the timings, on 1, 2 and 3 ranks, and with --chunk.
TEST(MpiAutoRebuild, BuildsAndRefitsFallOnTheFramesOfOneProcess) {
  if (!have_shared_scenes()) GTEST_SKIP() << "the shared scenes (" << shared_scenes() << ") are absent";
  const std::string dir = temp_dir("mpi_auto");
  // auto by the threshold rule: the default cost rule weighs measured times, which no two runs share.
  for (const std::string mode :
       {"-fpb 1", "-fpb 3", "-fpb auto --rebuild-rule threshold", "-fpb auto --rebuild-rule threshold --async-rebuild 2"}) {
    const std::string job = "render -scn wooddoll -res 24 16 --structure bvh8 " + mode + " -q -statsFile ";
    ASSERT_EQ(atracer(job + dir + "/one.csv").code, 0) << mode;
    const auto one = rows_without_timings(file_lines(dir + "/one.csv"));
    ASSERT_EQ(one.size(), kWooddollFrames + 1u);
    std::size_t builds = 0;
    for (const std::string& u : csv_column(file_lines(dir + "/one.csv"), 1)) builds += u == "build";
    if (mode.find("auto") != std::string::npos) {
      EXPECT_GE(builds, 2u) << mode << ": the test needs an animation where auto rebuilds";
      EXPECT_LT(builds, static_cast<std::size_t>(kWooddollFrames) / 2) << mode;
    }
    for (const unsigned ranks : {1u, 2u, 3u}) {
      const Outcome r = on_ranks(ranks, "exec $A " + job + dir + "/mpi.csv");
      ASSERT_EQ(r.code, 0) << mode << " " << ranks << ": " << r.output;
      EXPECT_EQ(rows_without_timings(file_lines(dir + "/mpi.csv")), one) << mode << " on " << ranks << " rank(s)";
    }
    ASSERT_EQ(atracer(job + dir + "/chunked.csv --chunk 4").code, 0) << mode;
    EXPECT_EQ(rows_without_timings(file_lines(dir + "/chunked.csv")), one) << mode << " --chunk 4";
    // --resume renders the missing frames with the rows an uninterrupted run has
    // (it used to say start or gap where that run says period, or build more).
    const std::string out = " -save --out " + dir + "/frames ";
    ASSERT_EQ(atracer(job + dir + "/resumed.csv" + out).code, 0) << mode;
    for (const int f : {0, 4, 5, 13, 28}) fs::remove(png(dir + "/frames", f));
    ASSERT_EQ(atracer(job + dir + "/resumed.csv" + out + "--resume").code, 0) << mode;
    EXPECT_EQ(rows_without_timings(file_lines(dir + "/resumed.csv")), one) << mode << " --resume";
    fs::remove_all(dir + "/frames");
  }
}

// Scenes of instances and of changing topology on 2 ranks, frames handed
// out in chunks: the images and stats rows (but the timings) are one
// process's. The robots trace through two levels (the chunks' first frames
// build them afresh), and so does a forest; a generated OBJ sequence whose triangles change at
// frames 2 and 4 rebuilds there on whichever rank holds them. Motion blur:
// of that sequence, and of the marbles' and robots' instances.
TEST(MpiScenes, TwoLevelAndTopologyChangingScenesRenderAsOneProcess) {
  const std::string dir = temp_dir("mpi_scenes");
  const std::string quad = "v 0 0 Z\nv 1 0 Z\nv 0 1 Z\nv 1 1 Z\nf 1 2 3\nf 2 4 3\n";
  const std::string five = "v 0 0 Z\nv 1 0 Z\nv 0 1 Z\nv 1 1 Z\nv 2 0 Z\nf 1 2 3\nf 2 4 3\nf 2 5 4\n";
  const std::string one = "v 0 0 Z\nv 1 0 Z\nv 0 1 Z\nf 1 2 3\n";
  const std::string frames[] = {quad, quad, five, five, one, one};
  for (int f = 0; f < 6; ++f) {
    std::string text = frames[f];
    for (auto at = text.find('Z'); at != std::string::npos; at = text.find('Z')) text.replace(at, 1, std::to_string(0.1 * f));
    write_text(dir + "/t_" + std::to_string(f) + ".obj", text);
  }
  // A forest (a scene of instances alone) of 30 copies of the built-in random triangles.
  write_text(dir + "/forest.json",
             R"({"scenes": {"f": {"generator": "forest", "params": {"mesh": "random", "instances": 30, "frames": 4, "seed": 2}}}})");
  std::vector<std::string> jobs = {"render --scene " + dir + "/t_%d.obj -res 20 20 -fpb 4 --chunk 2",
                                   "render --catalog " + dir + "/forest.json -scn f -res 24 24 -fpb 2 --chunk 2",
                                   // Motion blur across the changes of topology (the frames before them do not move).
                                   "render --scene " + dir + "/t_%d.obj -res 20 20 -fpb 2 --chunk 2 --shutter 0.5 --shutter-offset 0.25 --spp 3",
                                   // The marbles' instances blurred by the two levels.
                                   "render -scn marbles --frames 0:3 -res 24 24 -fpb 2 --chunk 2 --shutter 1 --spp 2"};
  if (have_shared_scenes()) {
    jobs.push_back("render -scn robots --frames 0:7 -res 32 24 -fpb 3 --chunk 3");
    jobs.push_back("render -scn robots --frames 0:5 -res 32 24 -fpb 3 --chunk 3 --shutter 0.5 --shutter-offset 0.25 --spp 2");
    // A skinned glTF character (Khronos SimpleSkin): its mesh deforms, refitted between rebuilds.
    jobs.push_back("render --scene " + shared_scenes() + "/gltf/SimpleSkin.gltf --frames 20:27 -res 24 24 -fpb 3 --chunk 3");
  }
  for (std::size_t j = 0; j < jobs.size(); ++j) {
    const std::string a = dir + "/a" + std::to_string(j), b = dir + "/b" + std::to_string(j);
    ASSERT_EQ(atracer(jobs[j] + " -q -save --out " + a + " -statsFile " + a + ".csv").code, 0) << jobs[j];
    const Outcome r = on_ranks(2, "exec $A " + jobs[j] + " -q -save --out " + b + " -statsFile " + b + ".csv");
    ASSERT_EQ(r.code, 0) << jobs[j] << ": " << r.output;
    // But for the meshes built: a rank whose chunk starts at frame 3 builds
    // the static meshes there (20 for the robots), one process only at 0.
    auto without_mesh_counts = [](std::vector<std::string> rows) {
      for (std::string& row : rows) row.resize(row.rfind(',', row.rfind(',', row.rfind(',') - 1) - 1) + 1);
      return rows;
    };
    EXPECT_EQ(without_mesh_counts(rows_without_timings(file_lines(b + ".csv"))), without_mesh_counts(rows_without_timings(file_lines(a + ".csv"))))
        << jobs[j];
    const std::size_t n = file_lines(a + ".csv").size() - 1;
    for (std::size_t f = 0; f < n; ++f) EXPECT_EQ(read_text(png(b, static_cast<int>(f))), read_text(png(a, static_cast<int>(f)))) << jobs[j] << " " << f;
  }
  const std::vector<std::string> reasons = csv_column(file_lines(dir + "/a0.csv"), 19);
  EXPECT_EQ(reasons, (std::vector<std::string>{"start", "", "topology", "", "topology", ""}));
}

TEST(MpiOneRank, MpirunOfOneRankIsOneProcess) {
  const std::string dir = temp_dir("mpi_one");
  Outcome r;
  r.code = run_command(mpirun(1) + ATRACER_BINARY + " render -scn marbles --frames 0:2 -res 24 24 -save --out " + dir + "/a", &r.output);
  ASSERT_EQ(r.code, 0) << r.output;
  ASSERT_EQ(run_command(std::string(ATRACER_BINARY) + " render -scn marbles --frames 0:2 -res 24 24 -q -save --out " + dir + "/b"), 0);
  for (int f = 0; f < 3; ++f) EXPECT_EQ(read_text(png(dir + "/a", f)), read_text(png(dir + "/b", f)));
}

}  // namespace
}  // namespace atracer::test
