// The command line under hostile use (issue 14 and the reviews after it): its
// forms, flags that do nothing in their command, tokens echoed in messages,
// names bench does not know, and threads that cannot be started. One
// regression test for each bug found by independent testing; everything is
// made in the tests' own temporary folders.
#include <unistd.h>

#include <string>
#include <vector>

#include "atracer/app/bench.h"
#include "atracer/render/image.h"
#include "hostile_util.h"
#include "test_util.h"

namespace atracer::test {
namespace {

// ---------------------------------------------------------------- command-line forms and flags

TEST(CommandLine, CommandLineFormsAndEmptyPaths) {
  const std::string dir = temp_dir("hostile_cli");
  write_quad_obj(dir + "/quad.obj");
  std::string out;
  ASSERT_EQ(run_command(kBin + " --scene " + dir + "/quad.obj --res 24x16 -q -save --out " + dir + "/o", &out), 0) << out;
  const Image img = read_image(dir + "/o/frame_00000.png");
  EXPECT_EQ(img.width, 24u);
  EXPECT_EQ(img.height, 16u);
  ASSERT_EQ(run_command(kBin + " --scene " + dir + "/quad.obj -res 20x12 -q -save --out " + dir + "/o", &out), 0) << out;
  EXPECT_EQ(read_image(dir + "/o/frame_00000.png").width, 20u);
  const std::pair<const char*, const char*> cases[] = {
      {"--scene ''", "--scene: the path is empty"},
      {"-statsFile ''", "-statsFile: the path is empty"},
      {"--out ''", "--out: the path is empty"},
      {"-scn ''", "-scn: the scene name is empty"},
      {"--res 24y16", "expected a whole number"},
  };
  for (const auto& [args, message] : cases) {
    EXPECT_EQ(run_command(kBin + " " + args + " -q", &out), 2) << args << ": " << out;
    EXPECT_NE(out.find(message), std::string::npos) << args << ": " << out;
  }
}

TEST(CommandLine, FlagsThatDoNothingInTheCommandAreUsageErrors) {
  const std::string dir = temp_dir("hostile_flags");
  write_quad_obj(dir + "/quad.obj");
  const std::string rays = quad_rays(dir);
  const std::pair<std::string, std::string> cases[] = {
      {"--scene " + dir + "/quad.obj --view-script 'wait 3' -q", "drives the viewer"},
      {"query --scene " + dir + "/quad.obj --rays " + rays + " -save", "query: -save does not apply"},
      {"query --scene " + dir + "/quad.obj --rays " + rays + " --render ao", "query: --render does not apply"},
      {"query --scene " + dir + "/quad.obj --rays " + rays + " -statsFile " + dir + "/s.csv", "query: -statsFile does not apply"},
      {"--scene " + dir + "/quad.obj --rays " + rays + " -q", "--rays belongs to 'atracer query'"},
  };
  for (const auto& [args, message] : cases) {
    std::string out;
    EXPECT_EQ(run_command(kBin + " " + args, &out), 2) << args << ": " << out;
    EXPECT_NE(out.find(message), std::string::npos) << args << ": " << out;
  }
  std::string out;
  EXPECT_EQ(run_command("env -u DISPLAY " + kBin + " view -scn random --view-script 'quit now'", &out), 1) << out;
  EXPECT_NE(out.find("'quit' takes nothing"), std::string::npos) << out;
  EXPECT_EQ(run_command(kBin + " report --help", &out), 0) << out;
  EXPECT_NE(out.find("usage: atracer report"), std::string::npos) << out;
}

TEST(CommandLine, BenchHelpIsHelpOnStdout) {
  std::string out;
  // bench --help is help, on stdout, exit 0.
  EXPECT_EQ(run_command(kBin + " bench --help 2>/dev/null", &out), 0);
  EXPECT_NE(out.find("usage: atracer bench"), std::string::npos) << out;
}

TEST(CommandLine, AScreenshotWithoutAFileNameFailsBeforeAnyWindowOpens) {
  std::string out;
  // A screenshot without a file name fails before any window opens.
  EXPECT_EQ(run_command("env -u DISPLAY " + kBin + " view -scn random --view-script 'screenshot'", &out), 1) << out;
  EXPECT_NE(out.find("'screenshot' needs a file name"), std::string::npos) << out;
}

// ---------------------------------------------------------------- echoed tokens

TEST(EchoedTokens, EchoedTokensAreCapped) {
  const std::string dir = temp_dir("hostile_echo");
  write_text(dir + "/secret.txt", "root:" + std::string(300, 'x') + ":0:0:root:/root:/bin/bash\n");
  write_text(dir + "/inc.aff", "i 0 secret.txt\n");
  std::string out;
  EXPECT_EQ(run_command(kBin + " info --scene " + dir + "/inc.aff", &out), 1) << out;
  EXPECT_NE(out.find("secret.txt:1: unknown keyword 'root:xxx"), std::string::npos) << out;
  EXPECT_EQ(out.find("/bin/bash"), std::string::npos) << "the whole line was echoed: " << out;
  EXPECT_LT(out.size(), 400u) << out;
}

TEST(EchoedTokens, EveryEchoedTokenIsCapped) {
  const std::string nines(300, '9'), xs(300, 'X');
  const std::string cases[] = {"--frames 0:" + nines, "-scn " + xs, "--structure " + xs, "--render " + xs,
                               "--animate " + xs, "--" + xs, xs, "bench --" + xs};
  for (const std::string& args : cases) {
    std::string out;
    EXPECT_NE(run_command(kBin + " " + args + " -q", &out), 0) << args.substr(0, 20);
    EXPECT_EQ(out.find(std::string(90, args.back())), std::string::npos) << "a token echoed in full: " << out;
    EXPECT_NE(out.find("..."), std::string::npos) << out;
  }
}

// ---------------------------------------------------------------- bench names

TEST(BenchNames, BenchRefusesNamesItDoesNotKnow) {
  const std::string dir = temp_dir("hostile_bench_names");
  const std::pair<std::string, std::string> cases[] = {
      {"bench --scenes nosuch --out " + dir, "--scenes: unknown scene 'nosuch'"},
      {"bench --structures nosuch --out " + dir, "--structures: unknown structure 'nosuch'"},
      {"bench --vs nosuch --out " + dir, "unknown structure 'nosuch'"},
  };
  for (const auto& [args, message] : cases) {
    std::string out;
    EXPECT_EQ(run_command(kBin + " " + args, &out), 2) << args << ": " << out;
    EXPECT_NE(out.find(message), std::string::npos) << out;
  }
  EXPECT_TRUE(listing(dir).empty()) << "an empty bench was written";
  // --quick keeps --scenes and --res given with it.
  const BenchOptions o = parse_bench_options({"--quick", "--scenes", "random", "--res", "16"});
  EXPECT_EQ(o.scenes, std::vector<std::string>{"random"});
  EXPECT_EQ(o.resolution, 16u);
  EXPECT_TRUE(o.quick);
}

// ---------------------------------------------------------------- threads

TEST(Threads, ThreadsThatCannotBeStartedAreAClearError) {
  const std::string dir = temp_dir("hostile_threads");
  write_quad_obj(dir + "/quad.obj");
  std::string out;
  // A process limit of 20 (ulimit -u counts threads) and 200 render threads. Root
  // ignores the limit, so as root (CI) the run drops to user nobody first.
  const std::string as_user = ::geteuid() == 0 ? "setpriv --reuid=65534 --regid=65534 --clear-groups " : "";
  if (!as_user.empty() && run_command(as_user + "test -x " + kBin + " -a -r " + dir + "/quad.obj") != 0) {
    // The checkout is not readable by nobody: the address-space limit then plays the same part.
    if (kSanitized) GTEST_SKIP() << "nobody cannot run " << kBin << ", and ulimit -v cannot be set under a sanitizer";
    const int code = run_command("ulimit -v 3000000 && " + kBin + " --scene " + dir + "/quad.obj -res 1024 1024 --render ao -th 1024 -q", &out);
    EXPECT_EQ(code, 1) << out;
    EXPECT_NE(out.find("cannot start 1024 threads (started "), std::string::npos) << out;
    return;
  }
  // Heavy tiles (AO at 1024x1024): the first threads must not finish every tile and exit
  // (freeing their slots) before the main thread has tried to start the rest.
  const int code = run_command(as_user + "bash -c 'ulimit -u 20 && " + kBin + " --scene " + dir +
                                   "/quad.obj -res 1024 1024 --render ao -th 200 -q'",
                               &out);
  EXPECT_EQ(code, 1) << out;
  EXPECT_NE(out.find("cannot start 200 threads (started "), std::string::npos) << out;
  EXPECT_EQ(out.find("terminate called"), std::string::npos) << out;
}

}  // namespace
}  // namespace atracer::test
