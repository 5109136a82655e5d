// Hostile outputs (issue 14 and the reviews after it): hits, stats, frames and
// reports written to character devices, FIFOs, symlinks, planted temporaries,
// their own inputs, full disks and closed or full stdout, and text that reaches
// a terminal, JSON or HTML. One regression test for each bug found by
// independent testing; everything is made in the tests' own temporary folders.
#include <sys/stat.h>
#include <sys/sysmacros.h>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "atracer/app/stats_writer.h"
#include "atracer/render/image.h"
#include "atracer/util/file_io.h"
#include "hostile_util.h"
#include "test_util.h"

namespace fs = std::filesystem;

namespace atracer::test {
namespace {

// ---------------------------------------------------------------- atomic writes through devices, FIFOs and symlinks

TEST(AtomicWrite, HitsToACharacterDeviceWriteThroughItAndLeaveItADevice) {
  const std::string dir = temp_dir("hostile_null_device");
  write_quad_obj(dir + "/quad.obj");
  const std::string null_dev = dir + "/null";
  if (::mknod(null_dev.c_str(), S_IFCHR | 0666, makedev(1, 3)) != 0)
    GTEST_SKIP() << "cannot mknod a null device here (" << std::strerror(errno) << "; CI runs as root and can)";
  std::string out;
  ASSERT_EQ(run_command(kBin + " query --scene " + dir + "/quad.obj --rays " + quad_rays(dir) + " --hits " + null_dev, &out), 0) << out;
  EXPECT_TRUE(is_char_device(null_dev)) << "the device was replaced by a regular file";
  // The same for every other writer: stats, report, PNG frames through a symlink to the device.
  ASSERT_EQ(run_command(kBin + " --scene " + dir + "/quad.obj -res 8 8 -q -statsFile " + null_dev, &out), 0) << out;
  EXPECT_TRUE(is_char_device(null_dev));
  const std::string frames = dir + "/frames";
  fs::create_directories(frames);
  fs::create_symlink(null_dev, frames + "/frame_00000.png");
  ASSERT_EQ(run_command(kBin + " --scene " + dir + "/quad.obj -res 8 8 -q -save --out " + frames, &out), 0) << out;
  EXPECT_TRUE(is_symlink(frames + "/frame_00000.png"));
  EXPECT_TRUE(is_char_device(null_dev));
  EXPECT_EQ(listing(frames), std::vector<std::string>{"frame_00000.png"}) << "a temporary was left behind";
}

TEST(AtomicWrite, HitsToAFifoAreStreamedToItsReader) {
  const std::string dir = temp_dir("hostile_fifo");
  write_quad_obj(dir + "/quad.obj");
  const std::string fifo = dir + "/hits.fifo";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0644), 0);
  std::string out;
  // The reader runs in the background; timeout keeps a regression from hanging the suite.
  ASSERT_EQ(run_command("cat " + fifo + " > " + dir + "/received & timeout 60 " + kBin + " query --scene " + dir +
                            "/quad.obj --rays " + quad_rays(dir) + " --hits " + fifo + "; rc=$?; wait; exit $rc",
                        &out),
            0)
      << out;
  EXPECT_TRUE(is_fifo(fifo));
  const std::string received = read_text(dir + "/received");
  EXPECT_EQ(std::count(received.begin(), received.end(), '\n'), 3) << received;
  EXPECT_NE(received.find("miss"), std::string::npos) << received;
}

TEST(AtomicWrite, HitsToStdoutGoThroughThePipe) {
  const std::string dir = temp_dir("hostile_stdout");
  write_quad_obj(dir + "/quad.obj");
  std::string out;
  ASSERT_EQ(run_command(kBin + " query --scene " + dir + "/quad.obj --rays " + quad_rays(dir) + " --hits /dev/stdout | cat", &out), 0);
  EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 3) << out;
  EXPECT_TRUE(is_char_device("/dev/null"));
}

TEST(AtomicWrite, ASymlinkIsFollowedAndKept) {
  const std::string dir = temp_dir("hostile_symlink");
  write_quad_obj(dir + "/quad.obj");
  write_text(dir + "/real_hits.txt", "old\n");
  fs::create_symlink("real_hits.txt", dir + "/hits.txt");  // relative, as users make them
  std::string out;
  ASSERT_EQ(run_command(kBin + " query --scene " + dir + "/quad.obj --rays " + quad_rays(dir) + " --hits " + dir + "/hits.txt", &out), 0) << out;
  EXPECT_TRUE(is_symlink(dir + "/hits.txt")) << "the symlink was replaced";
  const std::string hits = read_text(dir + "/real_hits.txt");
  EXPECT_EQ(std::count(hits.begin(), hits.end(), '\n'), 3) << hits;
  // A dangling link: the file it names is created.
  fs::create_symlink("new_hits.txt", dir + "/dangling.txt");
  ASSERT_EQ(run_command(kBin + " query --scene " + dir + "/quad.obj --rays " + quad_rays(dir) + " --hits " + dir + "/dangling.txt", &out), 0) << out;
  EXPECT_TRUE(is_symlink(dir + "/dangling.txt"));
  EXPECT_FALSE(read_text(dir + "/new_hits.txt").empty());
}

TEST(AtomicWrite, APlantedTemporarySymlinkIsNeverWrittenThrough) {
  const std::string dir = temp_dir("hostile_planted");
  write_quad_obj(dir + "/quad.obj");
  const std::string victim = dir + "/victim.txt";  // stands for a file outside --out
  write_text(victim, "precious\n");
  const std::string frames = dir + "/frames";
  fs::create_directories(frames);
  // Every name the old code or an obvious new one could use.
  for (const char* name : {"frame_00000.png.tmp", ".frame_00000.png.tmp", "frame_00000.png~", "stats.csv.tmp"})
    fs::create_symlink(victim, frames + "/" + name);
  std::string out;
  ASSERT_EQ(run_command(kBin + " --scene " + dir + "/quad.obj -res 16 16 -q -save --out " + frames, &out), 0) << out;
  EXPECT_EQ(read_text(victim), "precious\n");
  const Image img = read_image(frames + "/frame_00000.png");
  EXPECT_EQ(img.width, 16u);
  // The library call itself, with a planted PATH.tmp.
  fs::create_symlink(victim, dir + "/out.txt.tmp");
  write_file_atomic(dir + "/out.txt", "new\n");
  EXPECT_EQ(read_text(dir + "/out.txt"), "new\n");
  EXPECT_EQ(read_text(victim), "precious\n");
  EXPECT_TRUE(is_symlink(dir + "/out.txt.tmp"));
}

TEST(AtomicWrite, ReplacingAFileKeepsItsPermissionsAndLeavesNoTemporary) {
  const std::string dir = temp_dir("hostile_perms");
  write_text(dir + "/f.txt", "old");
  ASSERT_EQ(::chmod((dir + "/f.txt").c_str(), 0640), 0);
  write_file_atomic(dir + "/f.txt", "new");
  struct stat st{};
  ASSERT_EQ(::stat((dir + "/f.txt").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0640u);
  EXPECT_EQ(read_text(dir + "/f.txt"), "new");
  EXPECT_EQ(listing(dir), std::vector<std::string>{"f.txt"});
  expect_error([&] { write_file_atomic(dir, "x"); }, {dir, "it is a folder"});
}

// A regression guard for the bug that started issue 14: a test wrote --hits /dev/null
// and atracer renamed a regular file over it. This runs every writer at /dev/null.
TEST(AtomicWrite, DevNullStaysACharacterDevice) {
  ASSERT_TRUE(is_char_device("/dev/null")) << "/dev/null was already replaced before this test";
  const std::string dir = temp_dir("hostile_dev_null");
  write_quad_obj(dir + "/quad.obj");
  std::string out;
  EXPECT_EQ(run_command(kBin + " query --scene " + dir + "/quad.obj --rays " + quad_rays(dir) + " --hits /dev/null", &out), 0) << out;
  EXPECT_EQ(run_command(kBin + " --scene " + dir + "/quad.obj -res 8 8 -q -statsFile /dev/null", &out), 0) << out;
  write_file_atomic("/dev/null", "data");
  EXPECT_TRUE(is_char_device("/dev/null"));
}

TEST(FifoOutputs, AFifoOutputWithoutAReaderStopsAtOneSigterm) {
  const std::string dir = temp_dir("hostile_fifo_no_reader");
  ASSERT_EQ(::mkfifo((dir + "/frame_00000.png").c_str(), 0644), 0);
  std::string out;
  ASSERT_EQ(run_command("(" + kBin + " -scn random -res 4 4 -q -save --out " + dir +
                            " 2>&1 & pid=$!; sleep 1; kill -TERM $pid; wait $pid; echo rc=$?)",
                        &out),
            0);
  EXPECT_NE(out.find("rc=130"), std::string::npos) << "blocked in the FIFO's open: " << out;
  EXPECT_NE(out.find("frame_00000.png: interrupted"), std::string::npos) << out;
  EXPECT_TRUE(is_fifo(dir + "/frame_00000.png"));
}

// ---------------------------------------------------------------- outputs that are inputs

TEST(OutputPaths, AnOutputThatIsAnInputIsRefused) {
  const std::string dir = temp_dir("hostile_out_in");
  write_quad_obj(dir + "/quad.obj");
  const std::string rays = quad_rays(dir);
  write_text(dir + "/b.json", read_text(std::string(ATRACER_SOURCE_DIR) + "/fuzz/corpus/report/small-bench.json"));
  const std::pair<std::string, std::string> cases[] = {
      {"report " + dir + "/b.json -o " + dir + "/b.json", "is the input"},
      {"--scene " + dir + "/quad.obj -q -statsFile " + dir + "/quad.obj", "is the --scene input"},
      {"query --scene " + dir + "/quad.obj --rays " + rays + " --hits " + rays, "is the --rays input"},
      {"query --scene " + dir + "/quad.obj --rays " + rays + " --hits " + dir + "/quad.obj", "is the --scene input"},
      {"--scene " + dir + "/quad.obj -q -save --out " + dir + "/o -statsFile " + dir + "/o/frame_00000.png", "is a frame file"},
  };
  for (const auto& [args, message] : cases) {
    std::string out;
    EXPECT_EQ(run_command(kBin + " " + args, &out), 2) << args << ": " << out;
    EXPECT_NE(out.find(message), std::string::npos) << args << ": " << out;
  }
  EXPECT_EQ(read_text(dir + "/quad.obj").substr(0, 7), "v 0 0 0");
  EXPECT_NE(read_text(dir + "/b.json").find("atracer-bench/1"), std::string::npos);
}

// ---------------------------------------------------------------- full disks

TEST(FullDisk, AFailedWriteIsAnErrorAndLeavesNoPartialFile) {
  const std::string dir = temp_dir("hostile_full_disk");
  write_quad_obj(dir + "/quad.obj");
  const std::string frames = dir + "/frames";
  std::string out;
  // ulimit -f 2: files stop at 2 KiB; a 128x128 path-traced PNG (noise compresses badly) is far larger.
  const int code = run_command("ulimit -f 2 && " + kBin + " -scn random --render path -res 128 128 -q -save --out " + frames +
                                   " -statsFile " + dir + "/stats.csv",
                               &out);
  EXPECT_EQ(code, 1) << out;
  EXPECT_NE(out.find(frames + "/frame_00000.png: write failed"), std::string::npos) << out;
  EXPECT_FALSE(fs::exists(frames + "/frame_00000.png")) << "a truncated PNG was renamed into place";
  EXPECT_TRUE(listing(frames).empty()) << "the partial temporary was left";
  EXPECT_FALSE(fs::exists(dir + "/stats.csv")) << "a stats row was written for a frame that was not";
  // A device that is always full.
  expect_error([] { write_file_atomic("/dev/full", "data"); }, {"/dev/full: write failed", "No space left on device"});
}

TEST(FullDisk, AFullDiskLeavesTheStatsFileAtItsLastWholeRow) {
  const std::string dir = temp_dir("hostile_stats_full");
  std::string out;
  EXPECT_EQ(run_command("ulimit -f 2 && " + kBin + " -scn marbles -res 4 4 --frames 0:40 -q -statsFile " + dir + "/s.csv", &out), 1)
      << out;
  EXPECT_NE(out.find("s.csv: write to the stats file failed"), std::string::npos) << out;
  const std::string csv = read_text(dir + "/s.csv");
  ASSERT_FALSE(csv.empty());
  EXPECT_EQ(csv.back(), '\n') << "a partial row was left: ..." << csv.substr(csv.size() > 60 ? csv.size() - 60 : 0);
  for (const auto& row : parse_csv(csv)) EXPECT_EQ(row.size(), kStatsColumns);
}

// ---------------------------------------------------------------- stats CSV and JSON Lines

TEST(StatsCsv, LongAndOddScenePathsAreQuotedWholeRows) {
  const std::string dir = temp_dir("hostile_csv");
  const std::string odd = dir + "/a,b\n\"c\".obj";
  write_quad_obj(odd);
  const std::string long_dir = dir + "/" + std::string(200, 'd') + "/" + std::string(200, 'e') + "/" + std::string(200, 'f') +
                               "/" + std::string(200, 'g') + "/" + std::string(200, 'h') + "/" + std::string(200, 'i');
  fs::create_directories(long_dir);
  write_quad_obj(long_dir + "/quad.obj");
  for (const std::string& scene : {odd, long_dir + "/quad.obj"}) {
    const std::string stats = dir + "/stats.csv";
    std::string out;
    // The scene path is passed through a file so the shell never sees the newline.
    write_text(dir + "/args", scene);
    ASSERT_EQ(run_command(kBin + " --scene \"$(cat " + dir + "/args)\" --animate explode:3 -res 8 8 -q -statsFile " + stats, &out), 0)
        << out;
    const auto rows = parse_csv(read_text(stats));
    ASSERT_EQ(rows.size(), 4u) << read_text(stats);
    for (const auto& r : rows) ASSERT_EQ(r.size(), kStatsColumns) << read_text(stats);
    for (std::size_t f = 1; f < rows.size(); ++f) {
      EXPECT_EQ(rows[f][0], std::to_string(f - 1));
      EXPECT_EQ(rows[f][14], scene + " (explode)");
    }
  }
  // JSON Lines escape the structure name (quotes and control characters): the line parses back to it.
  StatsWriter w(dir + "/s.jsonl", "odd\"name\n", "a,b\n\"c\"", 1, 8, 8);
  w.write(FrameStats{});
  const std::string line = read_text(dir + "/s.jsonl");
  ASSERT_EQ(std::count(line.begin(), line.end(), '\n'), 1) << line;
  const nlohmann::json row = nlohmann::json::parse(line);
  EXPECT_EQ(row.at("structure"), "odd\"name\n");
  EXPECT_EQ(row.at("scene"), "a,b\n\"c\"");
}

// ---------------------------------------------------------------- stdout

TEST(Stdout, FailedWritesToStdoutAreErrors) {
  const std::string dir = temp_dir("hostile_stdout_full");
  write_quad_obj(dir + "/quad.obj");
  const std::string cases[] = {
      "query --scene " + dir + "/quad.obj --rays " + quad_rays(dir),
      "info --scene " + dir + "/quad.obj",
      "--list-scenes",
      "--list-structures",
      "--help",
  };
  for (const std::string& args : cases) {
    std::string out;
    // In a subshell, so that only stdout is redirected (run_command sends stderr to its pipe).
    EXPECT_EQ(run_command("(" + kBin + " " + args + " > /dev/full)", &out), 1) << args << ": " << out;
    EXPECT_NE(out.find("cannot write to standard output"), std::string::npos) << args << ": " << out;
    EXPECT_EQ(run_command("(" + kBin + " " + args + " >&-)", &out), 1) << args << " (stdout closed): " << out;
    EXPECT_NE(out.find("cannot write to standard output"), std::string::npos) << args << ": " << out;
  }
}

TEST(Stdout, HitsDashIsStdoutNotAFileNamedDash) {
  const std::string dir = temp_dir("hostile_hits_dash");
  write_quad_obj(dir + "/quad.obj");
  std::string out;
  // --hits - is stdout, not a file named '-'.
  ASSERT_EQ(run_command("cd " + dir + " && " + kBin + " query --scene quad.obj --rays " + quad_rays(dir) + " --hits -", &out), 0) << out;
  EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 3) << out;
  EXPECT_FALSE(fs::exists(dir + "/-"));
}

// ---------------------------------------------------------------- text written to terminals, JSON and HTML

TEST(OutputText, TextReachingATerminalOrJsonIsClean) {
  const std::string dir = temp_dir("hostile_terminal");
  std::string out;
  // The path holds real ESC and BEL bytes; it goes through a file so the shell (dash) passes it as it is.
  write_text(dir + "/esc_args", dir + "/\x1b]0;pwned\x07\x1b[31mred.obj");
  EXPECT_EQ(run_command(kBin + " info --scene \"$(cat " + dir + "/esc_args)\"", &out), 1) << out;
  EXPECT_EQ(out.find('\x1b'), std::string::npos) << "an escape sequence reached the terminal";
  EXPECT_NE(out.find("red.obj"), std::string::npos) << out;
  // A Latin-1 file name in JSON Lines stats: U+FFFD, so the line stays valid UTF-8 JSON.
  const std::string latin1 = dir + "/caf\xe9.obj";
  write_quad_obj(latin1);
  write_text(dir + "/args", latin1);
  ASSERT_EQ(run_command(kBin + " --scene \"$(cat " + dir + "/args)\" -res 4 4 -q -statsFile " + dir + "/s.jsonl", &out), 0) << out;
  const std::string line = read_text(dir + "/s.jsonl");
  EXPECT_NE(line.find("caf\\ufffd.obj"), std::string::npos) << line;
  EXPECT_EQ(line.find('\xe9'), std::string::npos);
  EXPECT_EQ(nlohmann::json::parse(line).at("scene").get<std::string>().substr(latin1.size() - 8), "caf\xef\xbf\xbd.obj");
}

TEST(OutputText, ReportChartsEscapeNamesFromTheJson) {
  const std::string dir = temp_dir("hostile_xss");
  std::string text = read_text(std::string(ATRACER_SOURCE_DIR) + "/fuzz/corpus/report/small-bench.json");
  ASSERT_FALSE(text.empty());
  const std::string evil = "<script>alert(1)</script><img src=x onerror=alert(2)>&";
  for (const char* const quoted : {"\"bvh\"", "\"wooddoll\""}) {
    const std::string name = quoted;
    for (std::size_t at; (at = text.find(name)) != std::string::npos;) text.replace(at, name.size(), "\"" + evil + name.substr(1, name.size() - 2) + "\"");
  }
  write_text(dir + "/x.json", text);
  std::string out;
  ASSERT_EQ(run_command(kBin + " report " + dir + "/x.json -o " + dir + "/x.html", &out), 0) << out;
  const std::string html = read_text(dir + "/x.html");
  EXPECT_NE(html.find("&lt;script&gt;alert(1)"), std::string::npos);
  EXPECT_EQ(html.find("<script>alert"), std::string::npos) << "a name from the JSON went into the page raw";
  EXPECT_EQ(html.find("<img src=x"), std::string::npos);
}

}  // namespace
}  // namespace atracer::test
