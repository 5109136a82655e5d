// atracer bench and report: the JSON matches its documented schema, medians
// and ratios come from the same run's repetitions, the CSV holds every
// repetition, and the HTML report's charts render in headless Chromium.
#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <map>
#include <string>
#include <vector>
#include <nlohmann/json.hpp>

#include "test_util.h"

namespace atracer::test {
namespace {

int run(const std::string& cmd, std::string* output = nullptr) { return run_command(cmd, output); }

class Bench : public ::testing::Test {
 protected:
  static constexpr int kResolution = kSanitized ? 24 : 40;
  static constexpr int kReps = kSanitized ? 2 : 3;
  // ctest runs each test in its own process: the bench runs once per build of
  // the binary (a stamp of its size and mtime), under a lock, and the other
  // tests read what it left.
  static void SetUpTestSuite() {
    dir_ = std::string(ATRACER_TEST_TMP) + "/bench";
    std::filesystem::create_directories(ATRACER_TEST_TMP);
    // Held until the end of this function (closing the file releases the lock).
    struct Lock {
      int fd;
      explicit Lock(const std::string& path) : fd(::open(path.c_str(), O_CREAT | O_RDWR | O_CLOEXEC, 0644)) {
        if (fd >= 0) ::flock(fd, LOCK_EX);
      }
      ~Lock() { if (fd >= 0) ::close(fd); }
      Lock(const Lock&) = delete;
      Lock& operator=(const Lock&) = delete;
    } lock(dir_ + ".lock");
    ASSERT_GE(lock.fd, 0);
    const auto bin = std::filesystem::path(ATRACER_BINARY);
    const std::string stamp = std::to_string(std::filesystem::file_size(bin)) + " " +
                              std::to_string(std::filesystem::last_write_time(bin).time_since_epoch().count());
    if (read_text(dir_ + "/stamp") != stamp) {
      temp_dir("bench");
      std::string out;
      // Procedural scenes so the test needs no data; small settings (smaller
      // still under the sanitizers, which run it 10-20x slower, and there
      // four structures, not all: the bench's code is the same for each, and
      // these four take its paths: a 4-wide and an 8-wide BVH, an interval
      // hierarchy, and a structure that cannot refit. With seven the run
      // took 166 s under TSan and held its ctest slot for all of them).
      const std::string structures = kSanitized ? " --structures sbvh,bvh8,sbih2,kdtree" : "";
      const int code = run(std::string(ATRACER_BINARY) + " bench --scenes marbles,random --res " + std::to_string(kResolution) +
                               " --reps " + std::to_string(kReps) + " --frames 3 --threads 1,2" + structures + " --out " + dir_,
                           &out);
      write_text(dir_ + "/log.txt", out);
      write_text(dir_ + "/code.txt", std::to_string(code));
      write_text(dir_ + "/stamp", stamp);
    }
    log_ = read_text(dir_ + "/log.txt");
    code_ = std::stoi(read_text(dir_ + "/code.txt"));
  }
  static nlohmann::json json() {
    std::ifstream in(dir_ + "/bench.json");
    nlohmann::json j;
    in >> j;
    return j;
  }
  static inline std::string dir_, log_;
  static inline int code_ = -1;
};

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

TEST_F(Bench, RunsShowsProgressAndWritesEveryOutput) {
  ASSERT_EQ(code_, 0) << log_;
  EXPECT_NE(log_.find("s left)"), std::string::npos) << "progress with time left";
  EXPECT_NE(log_.find("marbles / sbvh: build"), std::string::npos);
  for (const char* f : {"/bench.md", "/bench.csv", "/bench.json", "/bench.html", "/bench-build_ms.svg", "/bench-primary_mrays.svg"})
    EXPECT_TRUE(std::filesystem::exists(dir_ + f)) << f;
  std::ifstream md(dir_ + "/bench.md");
  const std::string text((std::istreambuf_iterator<char>(md)), std::istreambuf_iterator<char>());
  for (const char* t : {"Table 3.2", "Table 3.3", "Table 3.4", "Table 3.5", "Table 3.6", "Table 3.7", "Table 3.8", "Table 3.9",
                        "Table 3.10", "primary rays", "shadow rays", "ambient-occlusion", "diffuse-bounce", "thesis: BVH"})
    EXPECT_NE(text.find(t), std::string::npos) << t;
}

TEST_F(Bench, JsonMatchesItsDocumentedSchema) {
  ASSERT_EQ(code_, 0) << log_;
  const nlohmann::json j = json();
  EXPECT_EQ(j.at("schema"), "atracer-bench/1");
  EXPECT_TRUE(j.at("date").is_string());
  const auto& s = j.at("settings");
  EXPECT_EQ(s.at("resolution"), kResolution);
  EXPECT_EQ(s.at("reps"), kReps);
  EXPECT_EQ(s.at("frames"), 3);
  EXPECT_FALSE(s.at("quick").get<bool>());
  EXPECT_TRUE(s.at("baseline").is_string());
  EXPECT_EQ(s.at("threads"), (std::vector<unsigned>{1, 2}));
  EXPECT_TRUE(s.at("simd").is_string());
  ASSERT_EQ(j.at("scenes").size(), 2u);
  EXPECT_EQ(j.at("scenes")[0].at("name"), "marbles");
  EXPECT_GT(j.at("scenes")[0].at("triangles").get<int>(), 0);
  EXPECT_GE(j.at("structures").size(), kSanitized ? 4u : 6u);
  std::map<std::string, int> experiments;
  for (const auto& m : j.at("measurements")) {
    for (const char* key : {"experiment", "scene", "structure", "param", "unit"}) ASSERT_TRUE(m.at(key).is_string()) << key;
    ASSERT_TRUE(m.at("threads").is_number_unsigned());
    ASSERT_TRUE(m.at("reps").is_array());
    ++experiments[m.at("experiment")];
    const auto reps = m.at("reps").get<std::vector<double>>();
    if (reps.empty()) continue;
    EXPECT_DOUBLE_EQ(m.at("median").get<double>(), median(reps)) << "the median of the stored repetitions";
    EXPECT_DOUBLE_EQ(m.at("spread").get<double>(), *std::max_element(reps.begin(), reps.end()) - *std::min_element(reps.begin(), reps.end()));
  }
  for (const char* e : {"build_ms", "refit_ms", "memory_kb", "node_kb", "bytes_per_tri", "bytes_per_tri_index", "render_rebuild_ms", "render_refit4_ms",
                        "tri_tests_per_s", "render_threads_ms", "build_threads_ms", "primary_mrays", "shadow_mrays", "ao_mrays", "diffuse_mrays",
                        "packet_mrays", "packet_shadow_mrays", "grid_build_ms", "grid_render_ms"})
    EXPECT_GT(experiments[e], 0) << e;
  EXPECT_FALSE(j.at("thesis").empty());
}

// Tables 3.5 and 3.6 render each of a scene's frames (up to --frames 3),
// going round again to --reps renders: `random` is static (one frame), so
// without the wrap its medians would rest on a single render.
TEST_F(Bench, RenderTablesTakeEveryFrameAndAtLeastRepsRenders) {
  ASSERT_EQ(code_, 0) << log_;
  const std::map<std::string, std::size_t> frames = {{"marbles", 3}, {"random", 1}};
  const nlohmann::json j = json();
  int checked = 0;
  for (const auto& m : j.at("measurements")) {
    const std::string e = m.at("experiment");
    if (e != "render_rebuild_ms" && e != "render_refit4_ms") continue;
    const std::size_t expected = std::max<std::size_t>(frames.at(m.at("scene")), kReps);
    EXPECT_EQ(m.at("reps").size(), expected) << e << " of " << m.at("structure") << " on " << m.at("scene");
    ++checked;
  }
  // Both tables, both scenes, every structure of the run.
  EXPECT_EQ(checked, 2 * 2 * static_cast<int>(j.at("structures").size()));
}

TEST_F(Bench, RatiosComeFromFiguresOfTheSameRun) {
  ASSERT_EQ(code_, 0) << log_;
  const nlohmann::json j = json();
  const std::string baseline = j.at("settings").at("baseline");
  if (baseline.empty()) GTEST_SKIP() << "this build has no baseline structure (Embree)";
  std::map<std::string, double> base;
  auto key = [](const nlohmann::json& m) {
    return m.at("experiment").get<std::string>() + "|" + m.at("scene").get<std::string>() + "|" +
           std::to_string(m.at("threads").get<unsigned>()) + "|" + m.at("param").get<std::string>();
  };
  for (const auto& m : j.at("measurements"))
    if (m.at("structure") == baseline && !m.at("reps").empty()) base[key(m)] = m.at("median");
  int checked = 0;
  for (const auto& m : j.at("measurements")) {
    if (!m.contains("ratio_vs_baseline")) continue;
    ASSERT_NE(m.at("structure"), baseline);
    const double own = m.at("median"), b = base.at(key(m));
    const bool throughput = m.at("unit").get<std::string>().find("/s") != std::string::npos;
    EXPECT_NEAR(m.at("ratio_vs_baseline").get<double>(), throughput ? own / b : b / own, 1e-9 * (throughput ? own / b : b / own));
    ++checked;
  }
  EXPECT_GT(checked, 50);
}

TEST_F(Bench, CsvHoldsEveryRepetition) {
  ASSERT_EQ(code_, 0) << log_;
  std::size_t reps = 0;
  const nlohmann::json j = json();
  for (const auto& m : j.at("measurements")) reps += m.at("reps").size();
  std::ifstream csv(dir_ + "/bench.csv");
  std::size_t lines = 0;
  for (std::string l; std::getline(csv, l);) ++lines;
  EXPECT_EQ(lines, reps + 1) << "a header and one row per repetition";
}

TEST_F(Bench, HtmlReportChartsRenderInHeadlessChromium) {
  ASSERT_EQ(code_, 0) << log_;
  ASSERT_EQ(run("command -v chromium > /dev/null"), 0) << "chromium is missing: run scripts/setup.sh";
  // The report is built from the JSON: rebuild it with `atracer report` and open it.
  ASSERT_EQ(run(std::string(ATRACER_BINARY) + " report " + dir_ + "/bench.json -o " + dir_ + "/report.html"), 0);
  const std::string profile = temp_dir("bench_chromium");
  std::string dom;
  run("timeout 120 chromium --headless --no-sandbox --disable-gpu --disable-quic --no-first-run --disable-background-networking "
      "--disable-component-update --disable-sync --user-data-dir=" + profile + " --virtual-time-budget=5000 --dump-dom file://" +
          dir_ + "/report.html",
      &dom);
  const auto at = dom.find("data-bars=\"");
  ASSERT_NE(at, std::string::npos) << "the page's check script did not run";
  const int bars = std::stoi(dom.substr(at + 11));
  EXPECT_GT(bars, 50) << "chart bars with a non-empty rendered box";
  EXPECT_NE(dom.find("<table>"), std::string::npos);
}

/// `bench --animation`: every structure under each policy it has (a
/// structure that cannot refit only rebuilt), Embree's three modes, raycast
/// and AO, each a whole animation; render ms within the whole; the table
/// names the best of each side; a scene of instances (the marbles) also
/// flattened, with update ms and structure bytes, in a two-level table;
/// `atracer report` reads the file back.
TEST(BenchAnimation, TimesWholeAnimationsPerPolicyAgainstEmbreesBestMode) {
  const std::string dir = temp_dir("bench_animation");
  std::string out;
  const bool embree = run(std::string(ATRACER_BINARY) + " --list-structures | grep -qx embree") == 0;
  const std::string structures = std::string("bvh8,kdtree") + (embree ? ",embree" : "");
  ASSERT_EQ(run(std::string(ATRACER_BINARY) + " bench --animation --animation-frames 6 --scenes marbles --structures " + structures +
                    " --res " + std::to_string(kSanitized ? 16 : 32) + " --reps 2 --threads 1 --out " + dir,
                &out),
            0)
      << out;
  std::ifstream in(dir + "/bench-animation.json");
  const nlohmann::json j = nlohmann::json::parse(in);
  EXPECT_TRUE(j.at("settings").at("animation").get<bool>());
  EXPECT_EQ(j.at("scenes").at(0).at("animation_frames"), 6);
  std::map<std::string, double> total, render_only, update, bytes;
  for (const auto& m : j.at("measurements")) {
    const std::string key = m.at("structure").get<std::string>() + " " + m.at("param").get<std::string>();
    ASSERT_EQ(m.at("reps").size(), 2u) << key;
    if (m.at("experiment") == "animation_ms") total[key] = m.at("median");
    if (m.at("experiment") == "animation_render_ms") render_only[key] = m.at("median");
    if (m.at("experiment") == "animation_update_ms") update[key] = m.at("median");
    if (m.at("experiment") == "animation_bytes") bytes[key] = m.at("median");
  }
  // The marbles know their objects: every run through the two levels and
  // flattened (/flat).
  std::vector<std::string> expected;
  for (const char* mode : {"raycast", "ao"})
    for (const char* flat : {"", "/flat"}) {
      for (const char* policy : {"1", "4", "auto", "async"}) expected.push_back(std::string("bvh8 ") + mode + "/" + policy + flat);
      expected.push_back(std::string("kdtree ") + mode + "/1" + flat);
      if (embree) {
        expected.push_back(std::string("embree ") + mode + "/1" + flat);
        expected.push_back(std::string("embree-high ") + mode + "/1" + flat);
        expected.push_back(std::string("embree-low ") + mode + "/refit" + flat);
      }
    }
  EXPECT_EQ(total.size(), expected.size());
  for (const auto& key : expected) {
    ASSERT_TRUE(total.count(key) && render_only.count(key) && update.count(key) && bytes.count(key)) << key;
    EXPECT_GT(render_only.at(key), 0) << key;
    EXPECT_LT(render_only.at(key), total.at(key)) << key << ": the updates take time too";
    EXPECT_NEAR(update.at(key) + render_only.at(key), total.at(key), 1e-6 * total.at(key) + 0.2) << key;
    EXPECT_GT(bytes.at(key), 0) << key;
  }
  EXPECT_LT(bytes.at("bvh8 raycast/1"), bytes.at("bvh8 raycast/1/flat")) << "two levels hold one sphere, the soup 48";
  EXPECT_EQ(total.count("kdtree raycast/4"), 0u) << "the kd-tree cannot refit: rebuilt only";
  const std::string md = read_text(dir + "/bench-animation.md");
  EXPECT_NE(md.find("### Animation, raycast, 1 thread(s)"), std::string::npos) << md;
  EXPECT_NE(md.find("### Animation, ao, 1 thread(s)"), std::string::npos) << md;
  EXPECT_NE(md.find("| -fpb auto --async-rebuild ready |"), std::string::npos) << md;
  if (embree) {
    EXPECT_NE(md.find("against Embree's best"), std::string::npos) << md;
    EXPECT_NE(md.find("| Embree, flattened: "), std::string::npos) << md;
  }
  EXPECT_NE(md.find("### Two-level scenes, raycast, 1 thread(s)"), std::string::npos) << md;
  EXPECT_NE(md.find("| ours, flattened: "), std::string::npos) << md;
  ASSERT_EQ(run(std::string(ATRACER_BINARY) + " report " + dir + "/bench-animation.json -o " + dir + "/r.html", &out), 0) << out;
  EXPECT_NE(read_text(dir + "/r.html").find("Animation, raycast"), std::string::npos);
}

// bench --scale: a scene subdivided in the bench to each size, every
// experiment for every size, structure and thread count, the ns per
// triangle the build's ms over that many triangles, the tables, the plot,
// and the refusal of two runs at once.
TEST(BenchScale, MeasuresEveryExperimentAtEverySizeAndPlotsNsPerTriangle) {
  const std::string dir = temp_dir("bench_scale");
  std::string out;
  ASSERT_EQ(run(std::string(ATRACER_BINARY) + " bench --scale --scenes marbles --scale-sizes 80000,20000 --res 16 --reps 2 --threads 1,2 --out " +
                    dir,
                &out),
            0)
      << out;
  const nlohmann::json j = nlohmann::json::parse(read_text(dir + "/bench-scale.json"));
  EXPECT_TRUE(j["settings"]["scale"].get<bool>());
  EXPECT_EQ(j["settings"]["scale_sizes"], nlohmann::json::parse("[20000, 80000]")) << "sorted";
  std::map<std::string, std::vector<double>> reps;  // experiment|structure|threads|param
  for (const auto& m : j["measurements"])
    reps[m["experiment"].get<std::string>() + "|" + m["structure"].get<std::string>() + "|" + std::to_string(m["threads"].get<unsigned>()) + "|" +
         m["param"].get<std::string>()] = m["reps"].get<std::vector<double>>();
  std::vector<std::string> structures = {"bvh8"};
  for (const auto& s : j["structures"])
    if (s.get<std::string>() == "embree") structures.push_back("embree");
  for (const std::string& s : structures)
    for (const char* th : {"1", "2"})
      for (const auto& [param, n] : {std::pair{"20k", 20000.0}, std::pair{"80k", 80000.0}}) {
        const std::string key = std::string("|") + s + "|" + th + "|" + param;
        for (const char* exp : {"scale_cold_build_ms", "scale_build_ms", "scale_ns_per_triangle", "scale_primary_mrays"}) {
          ASSERT_EQ(reps[exp + key].size(), 2u) << exp << key;
          for (const double v : reps[exp + key]) EXPECT_GT(v, 0.0) << exp << key;
        }
        for (std::size_t r = 0; r < 2; ++r)
          EXPECT_NEAR(reps["scale_ns_per_triangle" + key][r], reps["scale_build_ms" + key][r] * 1e6 / n, 1e-6 * reps["scale_ns_per_triangle" + key][r]);
        for (const double v : reps["scale_peak_rss_mb" + key]) EXPECT_GT(v, 0.0) << "a build takes memory" << key;
      }
  const std::string md = read_text(dir + "/bench-scale.md");
  EXPECT_NE(md.find("### Scale, marbles, build ns per triangle, 1 thread(s)"), std::string::npos) << md;
  EXPECT_NE(md.find("| 20k | "), std::string::npos);
  EXPECT_NE(md.find("| 80k | "), std::string::npos);
  const std::string svg = read_text(dir + "/bench-scale-ns-per-triangle.svg");
  EXPECT_NE(svg.find("<polyline"), std::string::npos);
  EXPECT_NE(svg.find("marbles bvh8"), std::string::npos);
  EXPECT_NE(run(std::string(ATRACER_BINARY) + " bench --scale --motion-blur --out " + dir, &out), 0);
  EXPECT_NE(out.find("runs of their own"), std::string::npos) << out;
}

TEST(BenchReport, RejectsAFileThatIsNotABenchFile) {
  const std::string dir = temp_dir("bench_bad");
  write_text(dir + "/x.json", "{\"schema\": \"something-else\"}");
  std::string out;
  EXPECT_EQ(run(std::string(ATRACER_BINARY) + " report " + dir + "/x.json", &out), 1);
  EXPECT_NE(out.find("not an atracer bench file"), std::string::npos) << out;
  write_text(dir + "/y.json", "{not json");
  EXPECT_EQ(run(std::string(ATRACER_BINARY) + " report " + dir + "/y.json", &out), 1);
  EXPECT_NE(out.find("invalid JSON"), std::string::npos) << out;
  EXPECT_EQ(run(std::string(ATRACER_BINARY) + " bench --reps 0", &out), 2);
}

}  // namespace
}  // namespace atracer::test
