// Bench's figures (bench_internal.h) on disk: read back from a bench JSON file
// (from_json, every value checked), written as Markdown, CSV, JSON, SVG and
// HTML (write_outputs), and looked up (find, ratio against the baseline).
#include <algorithm>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <ostream>
#include <sstream>
#include <thread>
#include <utility>

#include "atracer/app/bench_internal.h"
#include "atracer/simd/simd.h"
#include "atracer/util/error.h"
#include "atracer/util/file_io.h"
#include "atracer/util/parse.h"

namespace fs = std::filesystem;

namespace atracer::bench_detail {

/// A Bench holding the figures of a JSON file written by an earlier run.
Bench Bench::from_json(const std::string& path, std::ostream& log) {
  return from_json_text(read_input_file(path, "bench JSON file"), path, log);
}

/// The same from the file's text; `path` names it in errors.
Bench Bench::from_json_text(const std::string& text, const std::string& path, std::ostream& log) {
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
  if (s.contains("motion_blur")) {
    if (!s["motion_blur"].is_boolean()) throw fail("settings.motion_blur", "expected true or false");
    o.motion_blur = s["motion_blur"].get<bool>();
  }
  if (s.contains("scale")) {
    if (!s["scale"].is_boolean()) throw fail("settings.scale", "expected true or false");
    o.scale = s["scale"].get<bool>();
    o.scale_sizes.clear();
    for (const json& n : array(s, "scale_sizes", "settings"))
      o.scale_sizes.push_back(static_cast<std::size_t>(whole(n, 1, 1073741824.0, "settings.scale_sizes[]")));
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

const Figure* Bench::find(const std::string& exp, const std::string& scene, const std::string& structure, unsigned threads,
                         const std::string& param) const {
  for (const Figure& f : figures_)
    if (f.experiment == exp && f.scene == scene && f.structure == structure && f.threads == threads && f.param == param) return &f;
  return nullptr;
}

/// Ours over the baseline's, oriented so that above 1 means better than the baseline.
double Bench::ratio(const Figure& f) const {
  // Embree reports its memory only in all: a node-only ratio against it would mislead.
  if (baseline_.empty() || f.structure == baseline_ || f.experiment == "node_kb") return std::nan("");
  const Figure* b = find(f.experiment, f.scene, baseline_, f.threads, f.param);
  if (!b || !(b->median() > 0) || !(f.median() > 0)) return std::nan("");
  return f.higher_is_better() ? f.median() / b->median() : b->median() / f.median();
}

void Bench::write_outputs() {
  std::error_code ec;
  fs::create_directories(o_.out_dir, ec);
  if (ec) throw Error(o_.out_dir, 0, "cannot create the output folder: " + ec.message());
  const std::string base = (fs::path(o_.out_dir) / (o_.animation ? "bench-animation" : o_.motion_blur ? "bench-motion-blur" : o_.scale ? "bench-scale" : o_.quick ? "bench-quick" : "bench")).string();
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
                   {"animation", o_.animation}, {"motion_blur", o_.motion_blur}, {"scale", o_.scale}, {"scale_sizes", o_.scale_sizes},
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

}  // namespace atracer::bench_detail
