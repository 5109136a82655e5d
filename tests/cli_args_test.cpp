// Command-line arguments that used to be taken wrongly (issue 42): flags that
// contradict each other, `build -o -`, and the thread limit's hint. Each runs
// the real atracer binary (or parse_options, as the binary does).
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "atracer/app/options.h"
#include "test_util.h"

namespace fs = std::filesystem;

namespace atracer::test {
namespace {

const std::string kBin = ATRACER_BINARY;

TEST(CliArgs, SmoothAndFlatTogetherAreAUsageError) {
  // The last one used to win in silence.
  expect_error([] { parse("--smooth --flat"); }, {"--smooth and --flat contradict each other"});
  expect_error([] { parse("info --flat -scn random --smooth"); }, {"--smooth and --flat contradict each other"});
  EXPECT_TRUE(*parse("--smooth").load.smooth);
  EXPECT_FALSE(*parse("--flat").load.smooth);
  std::string out;
  EXPECT_EQ(run_command(kBin + " info -scn random --flat --smooth", &out), 2) << out;
  EXPECT_NE(out.find("atracer: --smooth and --flat contradict each other: give one"), std::string::npos) << out;
}

TEST(CliArgs, BuildDashOutputWritesTheStructureToStandardOutput) {
  const std::string dir = temp_dir("cli_args_build_stdout");
  std::string out;
  // Standard output alone into s.ats, standard error into err.txt.
  ASSERT_EQ(run_command("(cd " + dir + " && " + kBin + " build -scn random --structure bvh -o - > s.ats 2> err.txt)", &out), 0)
      << out << read_text(dir + "/err.txt");
  EXPECT_FALSE(fs::exists(dir + "/-")) << "no file named '-'";
  EXPECT_NE(read_text(dir + "/err.txt").find("wrote standard output"), std::string::npos) << read_text(dir + "/err.txt");
  ASSERT_EQ(run_command(kBin + " build -scn random --structure bvh -q -o " + dir + "/file.ats", &out), 0) << out;
  const std::string piped = read_text(dir + "/s.ats");
  ASSERT_EQ(piped.rfind("ATRSTRUC", 0), 0u) << "a structure file, nothing else, on standard output";
  EXPECT_EQ(piped, read_text(dir + "/file.ats")) << "the same bytes as -o FILE";
  // And it loads.
  write_text(dir + "/r.rays", "0.5 0.5 -5 0 0 1\n");
  EXPECT_EQ(run_command(kBin + " query -scn random --structure-file " + dir + "/s.ats --rays " + dir + "/r.rays --hits " +
                            dir + "/h.txt",
                        &out),
            0)
      << out;
  // A write error on standard output is an error, not exit 0.
  EXPECT_EQ(run_command("(" + kBin + " build -scn random -q -o - > /dev/full)", &out), 1) << out;
  EXPECT_NE(out.find("cannot write to standard output"), std::string::npos) << out;
  // A terminal is refused (script(1) gives the command a pseudo-terminal).
  if (run_command("command -v script > /dev/null") == 0) {
    EXPECT_EQ(run_command("script -qec '" + kBin + " build -scn random -q -o -' /dev/null", &out), 2) << out;
    EXPECT_NE(out.find("standard output, which is a terminal"), std::string::npos) << out;
  }
}

TEST(CliArgs, TheThreadLimitNamesTheFlag) {
  // The library's message names no flag (the Python module names its argument); the
  // command line adds -th. 1024 threads' stacks (8 MiB each) do not fit in 2 GB of
  // address space; two chunks of rays make the query start them.
  if (kSanitized) GTEST_SKIP() << "ulimit -v cannot be set under a sanitizer";
  const std::string dir = temp_dir("cli_args_threads");
  std::string rays;
  for (int i = 0; i < 2048; ++i) rays += "0.5 0.5 -5 0 0 1\n";
  write_text(dir + "/r.rays", rays);
  std::string out;
  EXPECT_EQ(run_command("(ulimit -v 2000000 && " + kBin + " query -scn random --rays " + dir + "/r.rays --hits " + dir +
                            "/h.txt -th 1024)",
                        &out),
            1)
      << out;
  EXPECT_NE(out.find("atracer: error: cannot start 1024 threads (started "), std::string::npos) << out;
  EXPECT_NE(out.find("; ask for fewer threads (-th)\n"), std::string::npos) << out;
}

}  // namespace
}  // namespace atracer::test
