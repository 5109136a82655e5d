#include "atracer/app/bench.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <deque>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <ostream>
#include <sstream>
#include <thread>

#include "atracer/accel/accel.h"
#include "atracer/app/options.h"
#include "atracer/app/render_farm.h"
#include "atracer/render/integrators.h"
#include "atracer/scene/catalog.h"
#include "atracer/simd/simd.h"
#include "atracer/util/error.h"
#include "atracer/util/parallel.h"
#include "atracer/util/timer.h"
#include "atracer/util/file_io.h"
#include "atracer/util/parse.h"

namespace fs = std::filesystem;

namespace atracer {

void BenchOptions::apply_quick() {
  quick = true;
  resolution = 256;
  reps = 3;
  frames = 4;
  scenes = {"wooddoll", "hand", "toasters", "kitchen", "exploding-dragon", "sponza"};
  grid_bins = {16, 64, 256};
  grid_mlt = {4, 16, 64};
}

namespace {

std::vector<std::string> split(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  for (std::string w; std::getline(ss, w, ',');)
    if (!w.empty()) out.push_back(w);
  return out;
}

unsigned to_unsigned(const std::string& flag, const std::string& v, unsigned lo, unsigned hi) {
  unsigned x = 0;
  if (try_parse_number(v, x) != ParseStatus::Ok || x < lo || x > hi)
    throw UsageError(flag + ": expected a whole number in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " + quote_token(v));
  return x;
}

/// One figure: every repetition kept.
struct Figure {
  std::string experiment, scene, structure, param, unit;
  unsigned threads = 1;
  std::vector<double> reps;
  double median() const {
    std::vector<double> v = reps;
    std::sort(v.begin(), v.end());
    if (v.empty()) return std::nan("");
    return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
  }
  double spread() const {
    if (reps.empty()) return 0;
    return *std::max_element(reps.begin(), reps.end()) - *std::min_element(reps.begin(), reps.end());
  }
  bool higher_is_better() const { return unit.find("/s") != std::string::npos; }
};

/// The thesis's tables (../shared/docs/thesis.md), columns BVH SBVH BIH SBIH SBIH2.
struct ThesisRow { const char* experiment; const char* scene; double v[5]; };
const ThesisRow kThesis[] = {
    {"build_ms", "wooddoll", {34.3, 26.9, 44.9, 32.4, 21.8}},
    {"build_ms", "toasters", {51.5, 50.8, 83.9, 91.5, 96.8}},
    {"build_ms", "hand", {77.8, 79, 126.6, 110.6, 80}},
    {"build_ms", "exploding-dragon", {1371.2, 1372.1, 2026.1, 665.9, 582.0}},
    {"refit_ms", "wooddoll", {1.6, 2, 1.6, 1.3, 1.6}},
    {"refit_ms", "toasters", {2.8, 3.5, 2.4, 2.6, 3.3}},
    {"refit_ms", "hand", {4.6, 5.6, 4.2, 3.8, 4.8}},
    {"refit_ms", "exploding-dragon", {77.8, 91.4, 67.4, 50.6, 69}},
    {"node_kb", "wooddoll", {73.5, 38, 76, 9.5, 6.5}},
    {"node_kb", "toasters", {67, 67, 131, 67.5, 36}},
    {"node_kb", "hand", {99.5, 100, 198, 36.5, 26.5}},
    {"node_kb", "exploding-dragon", {1475, 1475, 2933, 57, 45}},
    {"render_rebuild_ms", "wooddoll", {255, 218, 751.6, 1216, 903}},
    {"render_rebuild_ms", "toasters", {934.4, 699.4, 2499, 2699, 1243}},
    {"render_rebuild_ms", "hand", {845, 417, 1988, 3066, 1158}},
    {"render_rebuild_ms", "exploding-dragon", {451.2, 252.7, 1196, 4435, 2215}},
    {"render_refit4_ms", "wooddoll", {281.3, 843, 818, 1423, 997}},
    {"render_refit4_ms", "toasters", {978, 3731, 2779, 2920, 1322}},
    {"render_refit4_ms", "hand", {916, 4274, 2284, 3478, 1258}},
    {"tri_tests_per_s", "wooddoll", {0.45, 0.99, 2.95, 4.1, 3.83}},
    {"tri_tests_per_s", "toasters", {0.92, 1.29, 2.85, 2.79, 2.27}},
    {"tri_tests_per_s", "hand", {1.14, 1.08, 3.27, 4.13, 2.84}},
    {"tri_tests_per_s", "exploding-dragon", {1.03, 0.70, 3.3, 5.07, 4.87}},
};
const char* const kThesisStructures[5] = {"bvh", "sbvh", "bih", "sbih", "sbih2"};

struct Experiment { const char* id; const char* table; const char* title; };
const Experiment kTables[] = {
    {"build_ms", "3.2", "Full build, ms"},
    {"refit_ms", "3.3", "Refit per frame, ms"},
    {"node_kb", "3.4", "Structure memory, KB of nodes alone (as the thesis counts: nodes x node size)"},
    {"memory_kb", "3.4", "Structure memory, KB in all (nodes + triangle references + triangle copies)"},
    {"bytes_per_tri", "3.4", "Structure memory, bytes per triangle"},
    {"bytes_per_tri_index", "3.4", "Structure memory, bytes per triangle with --leaf-layout index (ids, no triangle copies; '–': the structure keeps copies)"},
    {"render_rebuild_ms", "3.5", "Render ms per frame after a full rebuild (raycast + shadow ray)"},
    {"render_refit4_ms", "3.6", "Render ms per frame with refit, full rebuild every 4 frames"},
    {"tri_tests_per_s", "3.7", "Triangle intersections per second, millions"},
};

class Bench {
 public:
  Bench(const BenchOptions& o, std::ostream& log) : o_(o), log_(log) {}

  /// A Bench holding the figures of a JSON file written by an earlier run.
  static Bench from_json(const std::string& path, std::ostream& log) {
    return from_json_text(read_input_file(path, "bench JSON file"), path, log);
  }

  /// The same from the file's text; `path` names it in errors.
  static Bench from_json_text(const std::string& text, const std::string& path, std::ostream& log) {
    nlohmann::json j;
    try {
      j = nlohmann::json::parse(text);
    } catch (const nlohmann::json::exception& e) {
      throw Error(path, 0, std::string("invalid JSON: ") + e.what());
    }
    if (!j.is_object() || !j.contains("schema") || j["schema"] != "atracer-bench/1")
      throw Error(path, 0, "not an atracer bench file (schema atracer-bench/1)");
    // Every value checked for its type and range before it is converted: nlohmann's
    // own conversions throw without naming the key, and 1e300 to unsigned is UB.
    using nlohmann::json;
    auto fail = [&](const std::string& where, const std::string& what) -> Error {
      return Error(path, 0, where + ": " + what + " (the bench schema atracer-bench/1)");
    };
    auto at = [&](const json& o, const char* key, const std::string& where) -> const json& {
      if (!o.is_object() || !o.contains(key)) throw fail(where, std::string("missing key '") + key + "'");
      return o[key];
    };
    auto str = [&](const json& o, const char* key, const std::string& where) {
      const json& v = at(o, key, where);
      if (!v.is_string()) throw fail(where + "." + key, "expected a string, got " + cap_token(v.dump()));
      return v.get<std::string>();
    };
    auto whole = [&](const json& v, double lo, double hi, const std::string& where) {
      const double d = v.is_number() ? v.get<double>() : std::nan("");
      if (!(d >= lo && d <= hi) || d != std::floor(d))
        throw fail(where, "expected a whole number in [" + std::to_string(static_cast<long long>(lo)) + ", " +
                              std::to_string(static_cast<long long>(hi)) + "], got " + cap_token(v.dump()));
      return d;
    };
    auto uint = [&](const json& o, const char* key, double lo, double hi, const std::string& where) {
      return static_cast<unsigned>(whole(at(o, key, where), lo, hi, where + "." + key));
    };
    auto array = [&](const json& o, const char* key, const std::string& where) -> const json& {
      const json& v = at(o, key, where);
      if (!v.is_array()) throw fail(where + "." + key, "expected an array");
      return v;
    };
    BenchOptions o;
    const json& s = at(j, "settings", "bench");
    o.resolution = uint(s, "resolution", 1, 16384, "settings");
    o.reps = uint(s, "reps", 1, 1000000, "settings");
    o.frames = uint(s, "frames", 1, 1000000, "settings");
    if (!at(s, "quick", "settings").is_boolean()) throw fail("settings.quick", "expected true or false");
    o.quick = s["quick"].get<bool>();
    if (s.contains("animation")) {
      if (!s["animation"].is_boolean()) throw fail("settings.animation", "expected true or false");
      o.animation = s["animation"].get<bool>();
    }
    o.threads.clear();
    for (const json& t : array(s, "threads", "settings")) o.threads.push_back(static_cast<unsigned>(whole(t, 1, 1024, "settings.threads[]")));
    Bench b(o, log);
    b.baseline_ = str(s, "baseline", "settings");
    b.date_ = j.contains("date") ? str(j, "date", "bench") : "";
    for (const json& st : array(j, "structures", "bench")) {
      if (!st.is_string()) throw fail("structures[]", "expected a string, got " + cap_token(st.dump()));
      b.structures_.push_back(st.get<std::string>());
    }
    for (const json& sc : array(j, "scenes", "bench")) {
      const std::string name = str(sc, "name", "scenes[]");
      b.scenes_done_.push_back(name);
      b.triangles_[name] = static_cast<std::size_t>(whole(at(sc, "triangles", "scenes[]"), 0, 9007199254740992.0, "scenes[].triangles"));
      if (sc.contains("animation_frames"))
        b.animation_frames_[name] = static_cast<std::size_t>(whole(sc["animation_frames"], 0, 1e9, "scenes[].animation_frames"));
    }
    std::vector<unsigned> bins, mlt;
    std::size_t index = 0;
    for (const json& m : array(j, "measurements", "bench")) {
      const std::string where = "measurements[" + std::to_string(index++) + "]";
      Figure f{str(m, "experiment", where), str(m, "scene", where), str(m, "structure", where), str(m, "param", where),
               str(m, "unit", where), uint(m, "threads", 1, 1024, where), {}};
      for (const json& r : array(m, "reps", where)) {
        if (!r.is_number() || !std::isfinite(r.get<double>())) throw fail(where + ".reps[]", "expected a number, got " + cap_token(r.dump()));
        f.reps.push_back(r.get<double>());
      }
      if (f.experiment == "grid_build_ms") {
        b.o_.grid_structure = f.structure;
        const auto x = f.param.find('x');
        if (x == std::string::npos) throw Error(path, 0, "grid_build_ms param " + quote_token(f.param) + " is not BINSxLEAF");
        const unsigned bb = parse_number<unsigned>(f.param.substr(0, x), path + ": grid_build_ms param bins", 1, 1u << 20);
        const unsigned mm = parse_number<unsigned>(f.param.substr(x + 1), path + ": grid_build_ms param max leaf", 1, 1u << 20);
        if (std::find(bins.begin(), bins.end(), bb) == bins.end()) bins.push_back(bb);
        if (std::find(mlt.begin(), mlt.end(), mm) == mlt.end()) mlt.push_back(mm);
      }
      b.figures_.push_back(std::move(f));
    }
    b.o_.grid_bins = bins;
    b.o_.grid_mlt = mlt;
    return b;
  }

  /// The tables (as Markdown) and the charts (SVG) of the figures held.
  std::string markdown() const {
    std::ostringstream md;
    md << "# atracer bench" << (o_.animation ? " --animation" : o_.quick ? " --quick" : "") << "\n\n" << date_ << "; "
       << std::thread::hardware_concurrency() << " hardware threads; SIMD " << simd::kIsaName << "; " << o_.resolution << "x"
       << o_.resolution << "; bn 8, mlt 16;";
    if (!o_.animation)
      md << " medians of " << o_.reps << " runs after a warm-up (\"±\" is half the spread between the fastest and slowest run);";
    if (!baseline_.empty()) md << " \"(Nx)\" compares with **" << baseline_ << "** measured in the same run, above 1 = better;";
    if (o_.animation) {
      animation_tables(md);
      return md.str();
    }
    md << " frames per scene for tables 3.3, 3.5, 3.6: up to " << o_.frames
       << " (3.5 and 3.6: at least " << o_.reps << " renders, each frame by every structure in turn). The thesis's figures (AMD Sempron 1.4 GHz, "
       << "one thread, 2009; 'exploding-dragon' = its \"exploding dragon1\") stand beside ours where it has the scene.\n";
    for (const auto& t : kTables) table(md, t.id, std::string("Table ") + t.table + ": " + t.title);
    for (unsigned th : o_.threads) table(md, "render_threads_ms", "Table 3.10: render ms, " + std::to_string(th) + " thread(s)", th);
    for (unsigned th : o_.threads)
      table(md, "build_threads_ms", "Beyond the thesis: build ms on " + std::to_string(th) + " build thread(s)", th);
    const char* const rays[][2] = {{"primary_mrays", "primary"}, {"shadow_mrays", "shadow"}, {"ao_mrays", "ambient-occlusion (4 per hit)"},
                                   {"diffuse_mrays", "diffuse-bounce (1 per hit, closest hit)"},
                                   {"packet_mrays", "packet (camera rays in 4x4 pixel blocks, intersect_batch)"},
                                   {"packet_shadow_mrays", "packet shadow (their shadow rays, occluded_batch)"}};
    for (const auto& r : rays)
      for (unsigned th : o_.threads)
        table(md, r[0], std::string("Beyond the thesis: ") + r[1] + " rays, Mrays/s, " + std::to_string(th) + " thread(s)", th);
    grid_tables(md);
    return md.str();
  }

  /// One self-contained page: the tables and the charts inline.
  std::string html() const {
    std::ostringstream h;
    h << "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>atracer bench</title>\n<style>body{font-family:sans-serif;"
         "margin:2em;max-width:1400px}table{border-collapse:collapse;margin:1em 0;font-size:12px}td,th{border:1px solid #ccc;"
         "padding:3px 6px;text-align:right}td:first-child,th:first-child{text-align:left}th{background:#eee}</style></head><body>\n";
    std::istringstream md(markdown());
    bool in_table = false, header = false;
    for (std::string line; std::getline(md, line);) {
      if (line.rfind('|', 0) == 0) {
        if (line.rfind("|---", 0) == 0) continue;
        if (!in_table) { h << "<table>\n"; in_table = true; header = true; }
        h << "<tr>";
        std::stringstream cells(line.substr(1));
        for (std::string c; std::getline(cells, c, '|');) {
          if (c.find_first_not_of(' ') == std::string::npos) continue;
          h << (header ? "<th>" : "<td>") << escape(c) << (header ? "</th>" : "</td>");
        }
        h << "</tr>\n";
        header = false;
        continue;
      }
      if (in_table) { h << "</table>\n"; in_table = false; }
      if (line.rfind("### ", 0) == 0) h << "<h3>" << escape(line.substr(4)) << "</h3>\n";
      else if (line.rfind("# ", 0) == 0) h << "<h1>" << escape(line.substr(2)) << "</h1>\n";
      else if (!line.empty()) h << "<p>" << escape(line) << "</p>\n";
    }
    if (in_table) h << "</table>\n";
    h << "<h2>Charts</h2>\n";
    for (const auto& [exp, svg] : charts()) h << "<div>" << svg << "</div>\n";
    h << "<script>window.addEventListener('load',function(){var n=0;document.querySelectorAll('svg.chart rect.bar')"
         ".forEach(function(r){if(r.getBBox().height>0)n++;});document.title='atracer bench: charts rendered '+n;"
         "document.body.setAttribute('data-bars',n);});</script>\n</body></html>\n";
    return h.str();
  }

  std::size_t run() {
    structures_ = o_.structures;
    if (structures_.empty())
      for (const auto& n : accel_names())
        if (n != "brute" && n != "embree-low" && n != "embree-high") structures_.push_back(n);
    if (!o_.baseline.empty() && std::find(structures_.begin(), structures_.end(), o_.baseline) == structures_.end()) {
      bool known = false;
      for (const auto& n : accel_names()) known = known || n == o_.baseline;
      if (known) structures_.push_back(o_.baseline);
      else { log_ << "bench: baseline '" << o_.baseline << "' is unavailable in this build; no ratios\n"; baseline_.clear(); }
    }
    if (baseline_.empty() && !o_.baseline.empty()) {
      for (const auto& n : accel_names()) if (n == o_.baseline) baseline_ = n;
    }
    const std::string root = o_.scene_root.empty() ? default_scene_root() : o_.scene_root;
    total_steps_ = o_.scenes.size() * structures_.size() + 1;
    for (const auto& name : o_.scenes) {
      Scene scene;
      try {
        scene = Catalog::builtin().load(name, root);
      } catch (const std::exception& e) {
        log_ << "bench: skipping scene " << name << ": " << e.what() << "\n";
        steps_ += structures_.size();
        continue;
      }
      scenes_done_.push_back(name);
      triangles_[name] = scene.triangle_count();
      if (o_.animation) animation(scene, name);
      else {
        std::vector<std::string> measured;
        for (const auto& s : structures_)
          if (measure(scene, name, s)) measured.push_back(s);
        render_after_updates(scene, name, measured);
        rays_by_turns(scene, name, measured);
      }
    }
    if (!o_.animation) grid(root);
    write_outputs();
    return figures_.size();
  }

 private:
  void progress(const std::string& scene, const std::string& structure, const std::string& what) {
    const double elapsed = total_.ms() / 1000.0;
    const double left = steps_ > 0 ? elapsed / static_cast<double>(steps_) * static_cast<double>(total_steps_ - steps_) : 0.0;
    char buf[256];
    std::snprintf(buf, sizeof buf, "[%zu/%zu] %s / %s: %s (elapsed %.0f s, ~%.0f s left)", steps_ + 1, total_steps_,
                  scene.c_str(), structure.c_str(), what.c_str(), elapsed, left);
    log_ << buf << "\n" << std::flush;
  }

  Figure& figure(const std::string& exp, const std::string& scene, const std::string& structure, const std::string& unit,
                 unsigned threads = 1, const std::string& param = "") {
    figures_.push_back({exp, scene, structure, param, unit, threads, {}});
    return figures_.back();
  }

  template <class Fn>
  void repeat(Figure& f, Fn&& fn) {
    fn();  // warm-up
    for (unsigned r = 0; r < o_.reps; ++r) f.reps.push_back(fn());
  }

  BuildConfig config(unsigned threads = 1) const {
    BuildConfig c;
    c.threads = threads;
    c.split = o_.split;
    return c;
  }

  RenderSettings settings(unsigned threads) const {
    RenderSettings rs;
    rs.width = rs.height = o_.resolution;
    rs.threads = threads;
    return rs;
  }

  /// Every figure of one structure but tables 3.5 and 3.6 (render_after_updates);
  /// false when this build cannot make it.
  bool measure(const Scene& scene, const std::string& name, const std::string& structure) {
    std::unique_ptr<Accel> accel;
    try {
      accel = make_accel(structure);
    } catch (const std::exception& e) {
      log_ << "bench: skipping " << structure << ": " << e.what() << "\n";
      ++steps_;
      return false;
    }
    const std::size_t frames = std::min<std::size_t>(o_.frames, scene.frame_count());
    FrameData frame(scene, 0);
    progress(name, structure, "build (3.2), memory (3.4)");
    Figure& build = figure("build_ms", name, structure, "ms");
    repeat(build, [&] { const Timer t; accel->build(frame.view(), config()); return t.ms(); });
    const MemoryStats mem = accel->memory();
    figure("memory_kb", name, structure, "KB").reps = {static_cast<double>(mem.total()) / 1024.0};
    figure("bytes_per_tri", name, structure, "B").reps = {static_cast<double>(mem.total()) / static_cast<double>(scene.triangle_count())};
    figure("node_kb", name, structure, "KB").reps = {static_cast<double>(mem.node_bytes) / 1024.0};
    {
      // The same structure with ids in its leaves, where it honours the layout.
      BuildConfig c = config();
      c.leaf_layout = LeafLayout::index;
      auto indexed = make_accel(structure);
      indexed->build(frame.view(), c);
      if (indexed->leaf_layout() == LeafLayout::index)
        figure("bytes_per_tri_index", name, structure, "B").reps = {static_cast<double>(indexed->memory().total()) /
                                                                    static_cast<double>(scene.triangle_count())};
    }

    if (accel->supports_refit()) {
      progress(name, structure, "refit (3.3)");
      Figure& refit = figure("refit_ms", name, structure, "ms");
      for (std::size_t f = 0; f < std::max<std::size_t>(frames, o_.reps + 1); ++f) {
        frame.load(scene, f % frames);
        const Timer t;
        accel->refit(frame.view());
        if (f > 0) refit.reps.push_back(t.ms());
      }
    }

    // Table 3.10 and ray throughput, on frame 0.
    const auto integrator = make_integrator("raycast");
    frame.load(scene, 0);
    accel->build(frame.view(), config());
    const RenderContext ctx(*accel, scene, frame.view(), scene.camera_at(0));
    for (unsigned th : o_.threads) {
      progress(name, structure, "threads " + std::to_string(th) + ": build, render (3.10)");
      // The tree does not depend on the build threads, so ctx stays valid.
      Figure& build_th = figure("build_threads_ms", name, structure, "ms", th);
      repeat(build_th, [&] { const Timer t; accel->build(frame.view(), config(th)); return t.ms(); });
      Figure& by_threads = figure("render_threads_ms", name, structure, "ms", th);
      repeat(by_threads, [&] { return render(ctx, *integrator, settings(th)).ms; });
    }
    ++steps_;
    return true;
  }

  /// Tables 3.5 (and 3.7's triangle rate) and 3.6: render ms per frame after
  /// a rebuild, and with a refit between rebuilds every 4 frames, one
  /// thread. Each frame is rendered by every structure in turn, so a slow
  /// spell of the machine falls on all of them alike and their ratios hold
  /// (measured one structure after another, sbih2 over sbvh moved by up to
  /// 0.8x between runs on a shared machine).
  void render_after_updates(const Scene& scene, const std::string& name, const std::vector<std::string>& structures) {
    if (structures.empty()) return;
    const std::size_t frames = std::min<std::size_t>(o_.frames, scene.frame_count());
    const auto integrator = make_integrator("raycast");
    progress(name, "every structure", "render after rebuild (3.5, 3.7), with refit (3.6), frame by frame");
    struct Run {
      std::unique_ptr<Accel> accel;
      Figure *rebuild, *tri_rate, *refit4;
    };
    std::vector<Run> runs;
    for (const auto& s : structures) {
      Run r{make_accel(s), &figure("render_rebuild_ms", name, s, "ms"), &figure("tri_tests_per_s", name, s, "M/s"),
            &figure("render_refit4_ms", name, s, "ms")};
      runs.push_back(std::move(r));
    }
    // A scene of fewer frames than --reps (a static one: one) goes round
    // again, so that every median is of at least --reps renders.
    const std::size_t renders = std::max<std::size_t>(frames, o_.reps);
    FrameData frame(scene, 0);
    for (std::size_t i = 0; i < renders; ++i) {
      const std::size_t f = i % frames;
      frame.load(scene, f);
      for (Run& run : runs) {
        run.accel->build(frame.view(), config());
        const RenderContext ctx(*run.accel, scene, frame.view(), scene.camera_at(f));
        const RenderResult r = render(ctx, *integrator, settings(1));
        run.rebuild->reps.push_back(r.ms);
        // Structures without traversal counters (Embree) report none: no figure rather than a zero.
        if (r.stats.tris_tested > 0) run.tri_rate->reps.push_back(static_cast<double>(r.stats.tris_tested) / (r.ms * 1000.0));
      }
    }
    // Table 3.6: each structure's own tree, refitted for three frames of four.
    for (std::size_t i = 0; i < renders; ++i) {
      const std::size_t f = i % frames;
      frame.load(scene, f);
      for (Run& run : runs) {
        // i, not f: after a wrap the rhythm stays one rebuild in four.
        if (i % 4 == 0 || !run.accel->supports_refit()) run.accel->build(frame.view(), config());
        else run.accel->refit(frame.view());
        const RenderContext ctx(*run.accel, scene, frame.view(), scene.camera_at(f));
        run.refit4->reps.push_back(render(ctx, *integrator, settings(1)).ms);
      }
    }
  }

  // ------------------------------------------------------------ animation

  /// The policies of the animation experiment: -fpb 1, 4 and auto, and
  /// "async" (-fpb auto --async-rebuild ready, the worker's build on one
  /// thread); Embree's modes are `embree`/`embree-high` rebuilt every frame
  /// and `embree-low` refitted throughout ("refit").
  static constexpr const char* kOurPolicies[] = {"1", "4", "auto", "async"};
  static std::vector<std::string> policies(const std::string& structure, bool can_refit) {
    if (structure == "embree-low") return {"refit"};
    if (!can_refit) return {"1"};
    return {std::begin(kOurPolicies), std::end(kOurPolicies)};
  }
  static bool is_embree(const std::string& s) { return s.rfind("embree", 0) == 0; }
  static constexpr const char* kAnimationModes[] = {"raycast", "ao"};

  /// Total update and render ms of one run over the first `frames` frames.
  std::pair<double, double> animation_run(const Scene& scene, const std::string& structure, const std::string& mode,
                                          const std::string& policy, unsigned th, std::size_t frames) const {
    Options o;
    o.structure = structure;
    o.render_mode = mode;
    o.quiet = true;
    o.render = settings(th);
    o.build = config(th);
    o.integrator.ao_samples = 4;  // as the bench's AO rays: 4 per hit
    o.rebuild_auto = policy == "auto" || policy == "async";
    o.rebuild_every = policy == "4" ? 4 : policy == "refit" ? 1000000000u : 1;
    if (policy == "async") {
      o.async_rebuild = true;  // "ready": swapped in at the first frame that finds it built
      o.async_lag = 0;
      o.build.threads = 1;     // the worker's build leaves the render threads their cores
    }
    FrameRenderer r(o, scene);
    double update = 0, render_ms = 0;
    for (std::size_t f = 0; f < frames; ++f) {
      const FrameStats s = r.render_frame(f, f == 0);
      update += s.update_ms;
      render_ms += s.render_ms;
    }
    return {update, render_ms};
  }

  void animation(const Scene& scene, const std::string& name) {
    const std::size_t frames = std::min<std::size_t>(o_.animation_frames, scene.frame_count());
    animation_frames_[name] = frames;
    // One run first, not measured: the scene's pages and the thread pool warm.
    if (!structures_.empty()) {
      try { animation_run(scene, structures_.front(), "raycast", "1", o_.threads.front(), frames); } catch (const std::exception&) {}
    }
    std::vector<std::string> list = structures_;
    if (std::find(list.begin(), list.end(), "embree") != list.end())
      for (const char* e : {"embree-high", "embree-low"})
        if (std::find(list.begin(), list.end(), e) == list.end()) list.push_back(e);
    // Every run of the scene (structure, threads, mode, policy), then each
    // repetition taken by all of them in turn, as the ray columns are: one
    // after another, a slow spell of the shared machine fell on one side of
    // the best-against-best ratio.
    struct Run {
      std::string structure, policy;
      unsigned threads;
      const char* mode;
      Figure *total, *render_only;
    };
    std::vector<Run> runs;
    for (const auto& structure : list) {
      bool can_refit = false;
      try { can_refit = make_accel(structure)->supports_refit(); } catch (const std::exception& e) {
        log_ << "bench: skipping " << structure << ": " << e.what() << "\n";
        continue;
      }
      for (unsigned th : o_.threads)
        for (const char* mode : kAnimationModes)
          for (const auto& policy : policies(structure, can_refit)) {
            const std::string param = std::string(mode) + "/" + policy;
            runs.push_back({structure, policy, th, mode, &figure("animation_ms", name, structure, "ms", th, param),
                            &figure("animation_render_ms", name, structure, "ms", th, param)});
          }
    }
    for (unsigned rep = 0; rep < o_.reps; ++rep)
      for (const Run& run : runs) {
        progress(name, run.structure, std::string("animation, ") + run.mode + ", -fpb " + run.policy + ", " +
                                          std::to_string(run.threads) + " thread(s), " + std::to_string(frames) +
                                          " frames, run " + std::to_string(rep + 1) + " of " + std::to_string(o_.reps));
        const auto [update, render_ms] = animation_run(scene, run.structure, run.mode, run.policy, run.threads, frames);
        run.total->reps.push_back(update + render_ms);
        run.render_only->reps.push_back(render_ms);
      }
    steps_ += structures_.size();
  }

  /// Per render mode and thread count: each structure's whole-animation ms
  /// under each policy, Embree's three modes, and the best of each side.
  void animation_tables(std::ostream& md) const {
    md << " each cell: update + render ms summed over the scene's animation (its first " << o_.animation_frames
       << " frames at most), median of " << o_.reps << " runs (one warm-up run per scene first); AO with 4 rays per hit.\n";
    std::vector<std::string> ours, embree;
    for (const Figure& f : figures_) {
      if (f.experiment != "animation_ms") continue;
      auto& side = is_embree(f.structure) ? embree : ours;
      if (std::find(side.begin(), side.end(), f.structure) == side.end()) side.push_back(f.structure);
    }
    for (const char* mode : kAnimationModes)
      for (unsigned th : o_.threads) {
        md << "\n### Animation, " << mode << ", " << th << " thread(s): update + render ms over the whole animation\n\n"
           << "| scene (frames) | structure | -fpb 1 | -fpb 4 | -fpb auto | -fpb auto --async-rebuild ready | render ms -fpb 4 / -fpb 1 |\n"
           << "|---|---|---|---|---|---|---|\n";
        for (const auto& scene : scenes_done_) {
          const std::string label = scene + " (" + std::to_string(animation_frames_.count(scene) ? animation_frames_.at(scene) : 0) + ")";
          const Figure* best_ours = nullptr;
          std::string best_ours_policy;
          for (const auto& s : ours) {
            md << "| " << label << " | " << s << " | ";
            for (const char* policy : kOurPolicies) {
              const Figure* f = find("animation_ms", scene, s, th, std::string(mode) + "/" + policy);
              md << (f ? num(f->median()) : std::string("–")) << " | ";
              if (f && (!best_ours || f->median() < best_ours->median())) { best_ours = f; best_ours_policy = policy; }
            }
            const Figure* r1 = find("animation_render_ms", scene, s, th, std::string(mode) + "/1");
            const Figure* r4 = find("animation_render_ms", scene, s, th, std::string(mode) + "/4");
            md << (r1 && r4 ? num(r4->median() / r1->median()) + "x" : std::string("–")) << " |\n";
          }
          const Figure* best_embree = nullptr;
          std::string embree_cells;
          for (const auto& s : embree)
            for (const char* policy : {"1", "refit"}) {
              const Figure* f = find("animation_ms", scene, s, th, std::string(mode) + "/" + policy);
              if (!f) continue;
              embree_cells += s + (std::string(policy) == "refit" ? " refit " : " -fpb 1 ") + num(f->median()) + "; ";
              if (!best_embree || f->median() < best_embree->median()) best_embree = f;
            }
          if (!embree_cells.empty()) md << "| " << label << " | Embree: " << embree_cells << " | | | | | |\n";
          if (best_ours && best_embree)
            md << "| " << label << " | **best: " << best_ours->structure << " -fpb " << (best_ours_policy == "async" ? "auto --async-rebuild ready" : best_ours_policy) << " " << num(best_ours->median())
               << " against Embree's best, " << best_embree->structure
               << (best_embree->param.substr(best_embree->param.find('/') + 1) == "refit" ? " refit" : " -fpb 1")
               << " " << num(best_embree->median()) << ": " << num(best_embree->median() / best_ours->median()) << "x** | | | | | |\n";
        }
      }
  }

  /// The ray columns, Mrays/s: camera rays, shadow rays to the light, AO
  /// rays (4 per hit), one diffuse bounce (closest hit), and the camera rays
  /// and their shadow rays through the batch calls. Every structure traces
  /// the same ray sets (made from the baseline's hits, else the first
  /// structure's), and each repetition is taken by every structure in turn,
  /// as tables 3.5 and 3.6 are: measured one structure after another, a
  /// slow spell of the shared machine fell on one of them, and one cell's
  /// ratio to Embree read 0.69x-1.28x in three runs of the same binary.
  void rays_by_turns(const Scene& scene, const std::string& name, const std::vector<std::string>& structures) {
    if (structures.empty()) return;
    const FrameData frame(scene, 0);
    std::vector<std::unique_ptr<Accel>> accels;
    std::vector<RenderContext> ctxs;
    std::size_t source = 0;
    for (const auto& s : structures) {
      if (s == baseline_) source = accels.size();
      accels.push_back(make_accel(s));
      accels.back()->build(frame.view(), config());
    }
    ctxs.reserve(accels.size());
    for (const auto& a : accels) ctxs.emplace_back(*a, scene, frame.view(), scene.camera_at(0));
    const RaySets sets = ray_sets(ctxs[source]);
    for (unsigned th : o_.threads) {
      progress(name, "every structure", "threads " + std::to_string(th) + ": primary/shadow/AO/diffuse/packet rays, in turns");
      for (const auto& kind : sets.kinds()) {
        if (kind.rays->empty()) continue;
        std::vector<Figure*> figs;
        figs.reserve(structures.size());
        for (const auto& s : structures) figs.push_back(&figure(kind.experiment, name, s, "Mrays/s", th));
        for (const auto& ctx : ctxs) (void)rate(ctx, *kind.rays, kind.mode, th);  // warm-up
        for (unsigned r = 0; r < o_.reps; ++r)
          for (std::size_t k = 0; k < ctxs.size(); ++k) figs[k]->reps.push_back(rate(ctxs[k], *kind.rays, kind.mode, th));
      }
    }
  }

  enum class Mode { Closest, Any, ClosestBatch, AnyBatch };
  /// The ray sets of the ray columns.
  struct RaySets {
    std::vector<Ray> primary, shadow, ao, diffuse, blocked, blocked_shadow;
    struct Kind { const char* experiment; const std::vector<Ray>* rays; Mode mode; };
    std::vector<Kind> kinds() const {
      return {{"primary_mrays", &primary, Mode::Closest},      {"shadow_mrays", &shadow, Mode::Any},
              {"ao_mrays", &ao, Mode::Any},                    {"diffuse_mrays", &diffuse, Mode::Closest},
              {"packet_mrays", &blocked, Mode::ClosestBatch}, {"packet_shadow_mrays", &blocked_shadow, Mode::AnyBatch}};
    }
  };

  /// Mrays/s of `ctx`'s structure on `rs` in `mode`, on `th` threads.
  static double rate(const RenderContext& ctx, const std::vector<Ray>& rs, Mode mode, unsigned th) {
    const std::size_t chunk = 2048;  // a multiple of 16: batches break only at chunk ends
    const Timer t;
    parallel_for((rs.size() + chunk - 1) / chunk, th, [&](std::size_t c, unsigned) {
      const std::size_t begin = c * chunk, end = std::min(rs.size(), (c + 1) * chunk);
      thread_local std::vector<Ray> batch(chunk);
      thread_local std::vector<Hit> batch_hits(chunk);
      thread_local std::vector<std::uint8_t> batch_occ(chunk);
      if (mode == Mode::ClosestBatch) {
        std::copy(rs.begin() + static_cast<std::ptrdiff_t>(begin), rs.begin() + static_cast<std::ptrdiff_t>(end), batch.begin());
        ctx.accel.intersect_batch(std::span<Ray>(batch.data(), end - begin), std::span<Hit>(batch_hits.data(), end - begin));
      } else if (mode == Mode::AnyBatch) {
        ctx.accel.occluded_batch(std::span<const Ray>(rs.data() + begin, end - begin),
                                 std::span<std::uint8_t>(batch_occ.data(), end - begin));
      } else {
        for (std::size_t i = begin; i < end; ++i) {
          if (mode == Mode::Closest) { Ray r = rs[i]; Hit h; ctx.accel.intersect(r, h); }
          else ctx.accel.occluded(rs[i]);
        }
      }
    });
    return static_cast<double>(rs.size()) / std::max(t.ms(), 1e-6) / 1000.0;
  }

  /// The ray sets, from `ctx`'s structure's hits.
  RaySets ray_sets(const RenderContext& ctx) const {
    RaySets sets;
    sets.primary.resize(static_cast<std::size_t>(o_.resolution) * o_.resolution);
    const PinholeCamera cam(ctx.camera, o_.resolution, o_.resolution);
    for (unsigned y = 0; y < o_.resolution; ++y)
      for (unsigned x = 0; x < o_.resolution; ++x)
        sets.primary[static_cast<std::size_t>(y) * o_.resolution + x] = cam.ray(static_cast<float>(x) + 0.5f, static_cast<float>(y) + 0.5f);
    Rng rng(12345);
    const float ao_len = 0.25f * ctx.diagonal;
    // The offset hit point of ray r (traced to its hit h) and its normal facing r.
    auto hit_point = [&](const Ray& r, const Hit& h, Vec3& n) {
      n = geometric_normal(ctx.view, h.prim);
      if (dot(n, r.dir) > 0) n = -n;
      return r.org + r.dir * h.t + n * ctx.epsilon;
    };
    for (const Ray& r0 : sets.primary) {
      Ray r = r0;
      Hit h;
      if (!ctx.accel.intersect(r, h)) continue;
      Vec3 n;
      const Vec3 p = hit_point(r, h, n);
      sets.shadow.push_back({p, 0.0f, ctx.scene.light.position - p, 1.0f});
      for (int k = 0; k < 4; ++k) sets.ao.push_back({p, 0.0f, sample_cosine_hemisphere(n, rng), ao_len});
      sets.diffuse.push_back({p, 0.0f, sample_cosine_hemisphere(n, rng), kInfinity});
    }
    // The packet columns: the same camera rays in 4x4 pixel blocks (the
    // order the renderer's packets take), and the shadow rays of those that
    // hit, in that order, each set traced through the batch calls.
    sets.blocked.reserve(sets.primary.size());
    for (unsigned by = 0; by < o_.resolution; by += 4)
      for (unsigned bx = 0; bx < o_.resolution; bx += 4)
        for (unsigned y = by; y < std::min(by + 4, o_.resolution); ++y)
          for (unsigned x = bx; x < std::min(bx + 4, o_.resolution); ++x) sets.blocked.push_back(sets.primary[static_cast<std::size_t>(y) * o_.resolution + x]);
    {
      std::vector<Ray> traced = sets.blocked;
      std::vector<Hit> hits(traced.size());
      ctx.accel.intersect_batch(traced, hits);
      for (std::size_t i = 0; i < traced.size(); ++i) {
        if (!(traced[i].tmax < sets.blocked[i].tmax)) continue;
        Vec3 n;
        const Vec3 p = hit_point(traced[i], hits[i], n);
        sets.blocked_shadow.push_back({p, 0.0f, ctx.scene.light.position - p, 1.0f});
      }
    }
    return sets;
  }

  void grid(const std::string& root) {
    const std::string scene_name = o_.grid_scene.empty() ? (scenes_done_.empty() ? std::string() : scenes_done_.front()) : o_.grid_scene;
    if (scene_name.empty()) return;
    std::unique_ptr<Accel> accel;
    try { accel = make_accel(o_.grid_structure); } catch (const std::exception& e) { log_ << "bench: no grid: " << e.what() << "\n"; return; }
    const Scene scene = Catalog::builtin().load(scene_name, root);
    const FrameData frame(scene, 0);
    const auto integrator = make_integrator("raycast");
    progress(scene_name, o_.grid_structure, "bins x max-leaf grid (3.8, 3.9)");
    for (unsigned bins : o_.grid_bins)
      for (unsigned mlt : o_.grid_mlt) {
        BuildConfig c = config();
        c.bins = bins;
        c.max_leaf = mlt;
        const std::string param = std::to_string(bins) + "x" + std::to_string(mlt);
        Figure& b = figure("grid_build_ms", scene_name, o_.grid_structure, "ms", 1, param);
        repeat(b, [&] { const Timer t; accel->build(frame.view(), c); return t.ms(); });
        const RenderContext ctx(*accel, scene, frame.view(), scene.camera);
        Figure& r = figure("grid_render_ms", scene_name, o_.grid_structure, "ms", 1, param);
        repeat(r, [&] { return render(ctx, *integrator, settings(1)).ms; });
      }
    ++steps_;
  }

  const Figure* find(const std::string& exp, const std::string& scene, const std::string& structure, unsigned threads = 1,
                     const std::string& param = "") const {
    for (const Figure& f : figures_)
      if (f.experiment == exp && f.scene == scene && f.structure == structure && f.threads == threads && f.param == param) return &f;
    return nullptr;
  }

  /// Ours over the baseline's, oriented so that above 1 means better than the baseline.
  double ratio(const Figure& f) const {
    // Embree reports its memory only in all: a node-only ratio against it would mislead.
    if (baseline_.empty() || f.structure == baseline_ || f.experiment == "node_kb") return std::nan("");
    const Figure* b = find(f.experiment, f.scene, baseline_, f.threads, f.param);
    if (!b || !(b->median() > 0) || !(f.median() > 0)) return std::nan("");
    return f.higher_is_better() ? f.median() / b->median() : b->median() / f.median();
  }

  static std::string num(double v) {
    char buf[64];
    if (std::isnan(v)) return "–";
    if (std::fabs(v) >= 100) std::snprintf(buf, sizeof buf, "%.0f", v);
    else if (std::fabs(v) >= 10) std::snprintf(buf, sizeof buf, "%.1f", v);
    else std::snprintf(buf, sizeof buf, "%.2f", v);
    return buf;
  }

  std::string cell(const Figure* f) const {
    if (!f) return "–";
    std::string s = num(f->median());
    if (f->reps.size() > 1) s += " ±" + num(f->spread() / 2);
    const double r = ratio(*f);
    if (!std::isnan(r)) s += " (" + num(r) + "x)";
    return s;
  }

  void table(std::ostream& md, const std::string& exp, const std::string& title, unsigned threads = 1) const {
    md << "\n### " << title << "\n\n| scene | ";
    for (const auto& s : structures_) md << s << " | ";
    md << "thesis: BVH | SBVH | BIH | SBIH | SBIH2 |\n|---|";
    for (std::size_t i = 0; i < structures_.size() + 5; ++i) md << "---|";
    md << "\n";
    for (const auto& scene : scenes_done_) {
      md << "| " << scene << " (" << triangles_.at(scene) << " tris) | ";
      for (const auto& s : structures_) {
        const Figure* f = find(exp, scene, s, threads);
        md << (exp == "refit_ms" && !f ? std::string("rebuild") : cell(f)) << " | ";
      }
      const ThesisRow* t = nullptr;
      for (const auto& row : kThesis)
        if (exp == row.experiment && scene == row.scene) t = &row;
      for (int k = 0; k < 5; ++k) md << (t ? num(t->v[k]) : "–") << " | ";
      md << "\n";
    }
  }

  void write_outputs() {
    std::error_code ec;
    fs::create_directories(o_.out_dir, ec);
    if (ec) throw Error(o_.out_dir, 0, "cannot create the output folder: " + ec.message());
    const std::string base = (fs::path(o_.out_dir) / (o_.animation ? "bench-animation" : o_.quick ? "bench-quick" : "bench")).string();
    const std::time_t now = std::time(nullptr);
    char date[64];
    std::strftime(date, sizeof date, "%Y-%m-%d %H:%M UTC", std::gmtime(&now));
    date_ = date;
    write_file_atomic(base + ".md", markdown());

    std::ostringstream csv;
    csv << "experiment,scene,structure,threads,param,unit,rep,value\n";
    for (const Figure& f : figures_)
      for (std::size_t i = 0; i < f.reps.size(); ++i)
        csv << f.experiment << "," << f.scene << "," << f.structure << "," << f.threads << "," << f.param << "," << f.unit << ","
            << i << "," << f.reps[i] << "\n";
    write_file_atomic(base + ".csv", csv.str());

    nlohmann::json j;
    j["schema"] = "atracer-bench/1";
    j["date"] = date_;
    j["settings"] = {{"resolution", o_.resolution}, {"reps", o_.reps}, {"frames", o_.frames}, {"quick", o_.quick},
                     {"animation", o_.animation},
                     {"baseline", baseline_}, {"threads", o_.threads}, {"simd", simd::kIsaName},
                     {"hardware_threads", std::thread::hardware_concurrency()}};
    j["scenes"] = nlohmann::json::array();
    for (const auto& s : scenes_done_) {
      j["scenes"].push_back({{"name", s}, {"triangles", triangles_.at(s)}});
      if (animation_frames_.count(s)) j["scenes"].back()["animation_frames"] = animation_frames_.at(s);
    }
    j["structures"] = structures_;
    j["measurements"] = nlohmann::json::array();
    for (const Figure& f : figures_) {
      nlohmann::json m = {{"experiment", f.experiment}, {"scene", f.scene}, {"structure", f.structure}, {"threads", f.threads},
                          {"param", f.param}, {"unit", f.unit}, {"reps", f.reps}, {"median", f.median()}, {"spread", f.spread()}};
      const double r = ratio(f);
      if (!std::isnan(r)) m["ratio_vs_baseline"] = r;
      j["measurements"].push_back(m);
    }
    j["thesis"] = nlohmann::json::array();
    for (const auto& t : kThesis)
      for (int k = 0; k < 5; ++k)
        j["thesis"].push_back({{"experiment", t.experiment}, {"scene", t.scene}, {"structure", kThesisStructures[k]}, {"value", t.v[k]}});
    write_file_atomic(base + ".json", j.dump(1) + "\n");
    const auto svgs = charts();
    for (const auto& [exp, svg] : svgs) write_file_atomic(base + "-" + exp + ".svg", svg);
    write_report(base + ".json", base + ".html", log_);
    log_ << "bench: wrote " << base << ".md, .csv, .json, .html" << (svgs.empty() ? std::string() : " and " + base + "-*.svg") << " ("
         << figures_.size() << " figures, " << static_cast<int>(total_.ms() / 1000) << " s)\n";
  }

 public:
  /// The HTML report of a bench JSON file.
  static void write_report(const std::string& json_path, const std::string& html_path, std::ostream& log) {
    const Bench b = from_json(json_path, log);
    write_file_atomic(html_path, b.html());
  }

 private:
  void grid_tables(std::ostream& md) const {
    for (const char* exp : {"grid_build_ms", "grid_render_ms"}) {
      std::string scene;
      for (const Figure& f : figures_) if (f.experiment == exp) scene = f.scene;
      if (scene.empty()) continue;
      md << "\n### Table " << (std::string(exp) == "grid_build_ms" ? "3.8: build" : "3.9: render") << " ms of "
         << o_.grid_structure << " on " << scene << "; rows: bins, columns: max leaf triangles\n\n| bins | ";
      for (unsigned m : o_.grid_mlt) md << m << " | ";
      md << "\n|---|";
      for (std::size_t i = 0; i < o_.grid_mlt.size(); ++i) md << "---|";
      md << "\n";
      for (unsigned b : o_.grid_bins) {
        md << "| " << b << " | ";
        for (unsigned m : o_.grid_mlt) {
          const Figure* f = find(exp, scene, o_.grid_structure, 1, std::to_string(b) + "x" + std::to_string(m));
          md << (f ? num(f->median()) : "–") << " | ";
        }
        md << "\n";
      }
    }
  }

  /// One grouped bar chart per thesis table: a group per scene, a bar per structure.
  std::vector<std::pair<std::string, std::string>> charts() const {
    std::vector<std::pair<std::string, std::string>> out;
    const char* const colours[] = {"#4e79a7", "#f28e2b", "#e15759", "#76b7b2", "#59a14f", "#edc948", "#b07aa1", "#ff9da7", "#9c755f"};
    std::vector<std::pair<std::string, std::string>> charts;
    for (const auto& t : kTables) charts.emplace_back(t.id, std::string("Table ") + t.table + ": " + t.title);
    charts.emplace_back("primary_mrays", "Primary rays, Mrays/s (1 thread)");
    charts.emplace_back("ao_mrays", "Ambient-occlusion rays, Mrays/s (1 thread)");
    for (const auto& [exp, title] : charts) {
      double vmax = 0;
      for (const Figure& f : figures_) if (f.experiment == exp && f.threads == 1) vmax = std::max(vmax, f.median());
      if (!(vmax > 0)) continue;
      const int bar = 14, gap = 24, left = 60, top = 40, height = 220;
      const int group = static_cast<int>(structures_.size()) * bar + gap;
      const int width = left + group * static_cast<int>(scenes_done_.size()) + 160;
      std::ostringstream s;
      s << "<svg xmlns=\"http://www.w3.org/2000/svg\" class=\"chart\" width=\"" << width << "\" height=\"" << top + height + 60
        << "\" font-family=\"sans-serif\" font-size=\"11\">\n<text x=\"" << left << "\" y=\"20\" font-size=\"14\">" << title << "</text>\n"
        << "<line x1=\"" << left << "\" y1=\"" << top + height << "\" x2=\"" << width - 160 << "\" y2=\"" << top + height << "\" stroke=\"#333\"/>\n"
        << "<text x=\"5\" y=\"" << top + 10 << "\">" << num(vmax) << "</text>\n";
      for (std::size_t g = 0; g < scenes_done_.size(); ++g) {
        const int x0 = left + static_cast<int>(g) * group;
        s << "<text x=\"" << x0 << "\" y=\"" << top + height + 15 << "\">" << escape(scenes_done_[g]) << "</text>\n";
        for (std::size_t k = 0; k < structures_.size(); ++k) {
          const Figure* f = find(exp, scenes_done_[g], structures_[k]);
          if (!f) continue;
          const int h = static_cast<int>(std::lround(f->median() / vmax * height));
          s << "<rect class=\"bar\" x=\"" << x0 + static_cast<int>(k) * bar << "\" y=\"" << top + height - h << "\" width=\"" << bar - 2
            << "\" height=\"" << h << "\" fill=\"" << colours[k % 9] << "\"><title>" << escape(structures_[k]) << ": " << num(f->median()) << " "
            << escape(f->unit) << "</title></rect>\n";
        }
      }
      for (std::size_t k = 0; k < structures_.size(); ++k)
        s << "<rect x=\"" << width - 150 << "\" y=\"" << top + 14 * static_cast<int>(k) << "\" width=\"10\" height=\"10\" fill=\""
          << colours[k % 9] << "\"/><text x=\"" << width - 135 << "\" y=\"" << top + 9 + 14 * static_cast<int>(k) << "\">"
          << escape(structures_[k]) << "</text>\n";  // names come from a JSON file: escaped everywhere
      s << "</svg>\n";
      out.emplace_back(exp, s.str());
    }
    return out;
  }

  static std::string escape(const std::string& s) {
    std::string o;
    for (char c : s) {
      if (c == '<') o += "&lt;";
      else if (c == '>') o += "&gt;";
      else if (c == '&') o += "&amp;";
      else if (c == '"') o += "&quot;";
      else if (c == '\'') o += "&#39;";
      else if (c != '*') o += c;
    }
    return o;
  }

  BenchOptions o_;
  std::ostream& log_;
  std::string date_;
  std::vector<std::string> structures_, scenes_done_;
  std::map<std::string, std::size_t> animation_frames_;
  std::map<std::string, std::size_t> triangles_;
  std::string baseline_;
  std::deque<Figure> figures_;  // a deque: references stay valid as figures are added
  std::size_t steps_ = 0, total_steps_ = 0;
  Timer total_;
};

}  // namespace

BenchOptions parse_bench_options(const std::vector<std::string>& args) {
  BenchOptions o;
  bool quick = false;
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= args.size()) throw UsageError(a + ": missing value");
      return args[++i];
    };
    if (a == "--quick") quick = true;
    else if (a == "--animation") o.animation = true;
    else if (a == "--animation-frames") o.animation_frames = to_unsigned(a, value(), 1, 100000);
    else if (a == "--scenes") o.scenes = split(value());
    else if (a == "--structures") o.structures = split(value());
    else if (a == "--vs") o.baseline = value();
    else if (a == "--grid-structure") o.grid_structure = value();
    else if (a == "--grid-scene") o.grid_scene = value();
    else if (a == "--res") o.resolution = to_unsigned(a, value(), 8, 4096);
    else if (a == "--reps") o.reps = to_unsigned(a, value(), 1, 1000);
    else if (a == "--frames") o.frames = to_unsigned(a, value(), 1, 100000);
    else if (a == "--threads") { o.threads.clear(); for (const auto& t : split(value())) o.threads.push_back(to_unsigned("--threads", t, 1, 1024)); }
    else if (a == "--out") o.out_dir = value();
    else if (a == "--split") {
      const std::string v = value();
      if (!parse_four_way_split(v, o.split)) throw UsageError(std::string("--split: expected ") + kFourWaySplitNames + ", got " + quote_token(v));
    }
    else if (a == "--scene-root") o.scene_root = value();
    else if (a == "-h" || a == "--help") throw UsageError(bench_usage());
    else throw UsageError("bench: unknown option " + quote_token(a) + " (see atracer bench --help)");
  }
  // Names are checked now: an unknown one is a usage error, not an empty table.
  const Catalog& catalog = Catalog::builtin();
  for (const auto& sc : o.scenes)
    if (!catalog.find(sc)) throw UsageError("--scenes: unknown scene " + quote_token(sc) + " (see atracer --list-scenes)");
  if (!o.grid_scene.empty() && !catalog.find(o.grid_scene))
    throw UsageError("--grid-scene: unknown scene " + quote_token(o.grid_scene));
  for (const std::string* n : {&o.baseline, &o.grid_structure})
    if (!n->empty()) try { make_accel(*n); } catch (const Error& e) { throw UsageError(e.what()); }
  for (const auto& st : o.structures)
    try { make_accel(st); } catch (const Error& e) { throw UsageError(std::string("--structures: ") + e.what()); }
  if (quick) {
    // --quick sets the quick defaults; flags given with it still win.
    BenchOptions q = o;
    q.apply_quick();
    for (std::size_t i = 0; i < args.size(); ++i) {
      const std::string& a = args[i];
      if (a == "--scenes") q.scenes = o.scenes;
      else if (a == "--res") q.resolution = o.resolution;
      else if (a == "--reps") q.reps = o.reps;
      else if (a == "--frames") q.frames = o.frames;
    }
    return q;
  }
  return o;
}

std::string bench_usage() {
  return "usage: atracer bench [--quick] [--scenes a,b] [--structures x,y] [--vs NAME] [--res N] [--reps N]\n"
         "                     [--frames N] [--threads 1,2] [--grid-structure NAME] [--grid-scene NAME] [--out DIR]\n"
         "                     [--scene-root DIR] [--split thesis|optimal|interval|visit|wide] [--animation [--animation-frames 100]]";
}

std::size_t run_bench(const BenchOptions& options, std::ostream& log) { return Bench(options, log).run(); }

void write_bench_report(const std::string& json_path, const std::string& html_path, std::ostream& log) {
  Bench::write_report(json_path, html_path, log);
}

std::string bench_report_html(const std::string& json_text, const std::string& source, std::ostream& log) {
  return Bench::from_json_text(json_text, source, log).html();
}

}  // namespace atracer
