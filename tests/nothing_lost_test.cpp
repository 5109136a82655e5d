// Nothing lost: a render killed (SIGKILL: a crash) or interrupted (SIGINT)
// partway through an animation leaves every finished frame's PNG whole and its
// stats row complete, and a run that fails leaves earlier output untouched.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <thread>

#include "atracer/app/stats_writer.h"
#include "atracer/render/image.h"
#include "test_util.h"

extern char** environ;

namespace atracer::test {
namespace {

namespace fs = std::filesystem;

/// Starts the atracer binary with `args`, stdout and stderr into `log`.
pid_t spawn_atracer(const std::vector<std::string>& args, const std::string& log) {
  std::vector<std::string> all{ATRACER_BINARY};
  all.insert(all.end(), args.begin(), args.end());
  std::vector<char*> argv;
  argv.reserve(all.size() + 1);
  for (auto& a : all) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&fa, 1, 2);
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  return rc == 0 ? pid : -1;
}

std::set<std::size_t> png_frames(const std::string& dir) {
  std::set<std::size_t> frames;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string n = e.path().filename().string();
    if (n.rfind("frame_", 0) == 0 && e.path().extension() == ".png") frames.insert(std::stoul(n.substr(6, 5)));
  }
  return frames;
}

/// Waits until at least n frames are on disk (or 120 s pass).
void wait_for_frames(const std::string& dir, std::size_t n) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  while (png_frames(dir).size() < n && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
}

/// Every PNG decodes to the full image; every stats line is a whole row of
/// 20 fields; rows are frames 0..k-1 in order; returns the rows' frames.
std::set<std::size_t> check_output(const std::string& dir, const std::string& stats, unsigned w, unsigned h) {
  for (std::size_t f : png_frames(dir)) {
    char name[32];
    std::snprintf(name, sizeof name, "frame_%05zu.png", f);
    const Image img = read_image(dir + "/" + name);  // throws on a truncated file
    EXPECT_EQ(img.width, w) << name;
    EXPECT_EQ(img.height, h) << name;
  }
  const std::string text = read_text(stats);
  EXPECT_FALSE(text.empty());
  EXPECT_EQ(text.back(), '\n') << "the last stats row is cut off";
  std::istringstream in(text);
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line.rfind("frame,update,", 0), 0u) << line;
  std::set<std::size_t> rows;
  while (std::getline(in, line)) {
    EXPECT_EQ(static_cast<std::size_t>(std::count(line.begin(), line.end(), ',')), kStatsColumns - 1) << line;
    const std::size_t f = std::stoul(line);
    EXPECT_EQ(f, rows.size()) << "rows out of order";
    rows.insert(f);
  }
  return rows;
}

// AO at 8 samples makes a frame take ~100 ms (more under sanitizers), so the
// kill lands mid-animation and, most of the time, mid-frame.
std::vector<std::string> slow_animation(const std::string& dir) {
  return {"-scn", "marbles", "-res", "160", "120", "--render", "ao", "--ao-samples", "8", "-th", "2", "-save",
          "--out", dir, "-statsFile", dir + "/stats.csv", "-q"};
}

TEST(NothingLost, KilledMidAnimationKeepsEveryFinishedFrameAndRow) {
  const std::string dir = temp_dir("killed");
  write_text(dir + "/notes.txt", "mine\n");
  const pid_t pid = spawn_atracer(slow_animation(dir), dir + "/log.txt");
  ASSERT_GT(pid, 0);
  wait_for_frames(dir, 3);
  // Aim between frame writes: wait a little into the next frame.
  std::this_thread::sleep_for(std::chrono::milliseconds(37));
  ASSERT_EQ(kill(pid, SIGKILL), 0);
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFSIGNALED(status)) << "finished before the kill; make the frames slower";
  const std::set<std::size_t> pngs = png_frames(dir);
  ASSERT_GE(pngs.size(), 3u);
  EXPECT_LT(pngs.size(), 60u);
  const std::set<std::size_t> rows = check_output(dir, dir + "/stats.csv", 160, 120);
  // A frame's PNG is renamed into place before its row is written: a kill
  // between the two leaves one PNG, the last, without a row. Nothing else.
  EXPECT_TRUE(rows == pngs || (pngs.size() == rows.size() + 1 && !pngs.empty() && !rows.count(*pngs.rbegin())))
      << pngs.size() << " PNGs, " << rows.size() << " rows";
  for (std::size_t f : rows) EXPECT_TRUE(pngs.count(f)) << "row without its frame: " << f;
  EXPECT_EQ(read_text(dir + "/notes.txt"), "mine\n");
  std::printf("killed after %zu PNGs and %zu stats rows\n", pngs.size(), rows.size());
}

TEST(NothingLost, InterruptFinishesTheFrameInFlightAndSaysSo) {
  const std::string dir = temp_dir("interrupted");
  const pid_t pid = spawn_atracer(slow_animation(dir), dir + "/log.txt");
  ASSERT_GT(pid, 0);
  wait_for_frames(dir, 2);
  ASSERT_EQ(kill(pid, SIGINT), 0);
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 130);
  const std::set<std::size_t> pngs = png_frames(dir);
  const std::set<std::size_t> rows = check_output(dir, dir + "/stats.csv", 160, 120);
  EXPECT_EQ(rows, pngs) << "after an interrupt every frame on disk has its row";
  EXPECT_LT(pngs.size(), 60u);
  const std::string log = read_text(dir + "/log.txt");
  EXPECT_NE(log.find("interrupted after " + std::to_string(pngs.size()) + " frame(s)"), std::string::npos) << log;
  for (const auto& e : fs::directory_iterator(dir))
    EXPECT_NE(e.path().extension(), ".tmp") << "a clean stop leaves no temporary file: " << e.path();
}

TEST(NothingLost, AFailingRunLeavesTheLastRunsFramesAndStats) {
  const std::string dir = temp_dir("rerun");
  const std::string ok = "-scn marbles --frames 0:2 -res 32 24 -save --out " + dir + " -statsFile " + dir +
                         "/stats.csv -q";
  std::string out;
  ASSERT_EQ(run_command(std::string(ATRACER_BINARY) + " " + ok, &out), 0) << out;
  const std::string stats = read_text(dir + "/stats.csv");
  const std::string frame0 = read_text(dir + "/frame_00000.png");
  ASSERT_FALSE(stats.empty());
  // Fails while loading the scene, then while rendering the first frame
  // (memory), then on a bad catalog: each time the same output paths.
  for (const std::string& bad : {std::string(ATRACER_BINARY) + " --scene /nonexistent.obj",
                                 "ATRACER_MEMORY_LIMIT=1M " + std::string(ATRACER_BINARY) + " -scn marbles -res 4096 4096",
                                 std::string(ATRACER_BINARY) + " --catalog /nonexistent.json -scn marbles"}) {
    EXPECT_EQ(run_command(bad + " -save --out " + dir + " -statsFile " + dir + "/stats.csv -q", &out), 1) << bad;
    EXPECT_EQ(read_text(dir + "/stats.csv"), stats) << bad;
    EXPECT_EQ(read_text(dir + "/frame_00000.png"), frame0) << bad;
  }
}

TEST(NothingLost, AResumeWhoseNextRowCannotBeWrittenKeepsTheRowsItKept) {
  // --resume writes the kept rows (atomically), then appends; a row that could not
  // be appended was cut off at offset 0 of the O_APPEND descriptor: every kept row lost.
  const std::string dir = temp_dir("lost_resume_fsize");
  const std::string job = std::string(ATRACER_BINARY) + " -scn marbles --frames 0:5 -res 8 8 -q -save --out " + dir +
                          " -statsFile " + dir + "/s.csv";
  std::string out;
  ASSERT_EQ(run_command(job, &out), 0) << out;
  const std::vector<std::string> rows = file_lines(dir + "/s.csv");
  ASSERT_EQ(rows.size(), 7u);
  fs::remove(dir + "/frame_00005.png");
  // The file may hold the header and the 5 kept rows, but not the 6th row.
  std::size_t kept = 0;
  for (std::size_t i = 0; i < 6; ++i) kept += rows[i].size() + 1;
  const std::string limit = "prlimit --fsize=" + std::to_string(kept + 8) + " -- ";
  EXPECT_EQ(run_command(limit + job + " --resume", &out), 1) << out;
  EXPECT_NE(out.find("write to the stats file failed"), std::string::npos) << out;
  EXPECT_EQ(file_lines(dir + "/s.csv"), std::vector<std::string>(rows.begin(), rows.begin() + 6)) << "the kept rows are whole";
}

}  // namespace
}  // namespace atracer::test
