#pragma once
/// \file The insides of `atracer bench` (bench.h), shared by its parts and
/// by nothing else:
///  - bench_options.cpp: BenchOptions::apply_quick, parse_bench_options, bench_usage;
///  - bench_thesis.cpp: the thesis's own figures (kThesis) and the experiments
///    of its tables (kTables);
///  - bench_figures.cpp: Figure lookups (find, ratio), a Bench read back from a
///    bench JSON file, and the files a run writes (write_outputs);
///  - bench_measure.cpp: the measurements (builds, refits, renders, ray
///    columns, the grid, --animation runs) and run_bench;
///  - bench_motion.cpp: --motion-blur's measurements and tables;
///  - bench_scale.cpp: --scale's measurements, tables and plot;
///  - bench_report.cpp: the Markdown tables, SVG charts and HTML page, and
///    write_bench_report and bench_report_html.
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <deque>
#include <iosfwd>
#include <map>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "atracer/accel/config.h"
#include "atracer/app/bench.h"
#include "atracer/core/ray.h"
#include "atracer/render/renderer.h"
#include "atracer/scene/scene.h"
#include "atracer/util/timer.h"

namespace atracer::bench_detail {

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

// bench_thesis.cpp

/// One row of the thesis's tables (../shared/docs/thesis.md), columns BVH SBVH BIH SBIH SBIH2.
struct ThesisRow { const char* experiment; const char* scene; double v[5]; };
extern const std::span<const ThesisRow> kThesis;
extern const char* const kThesisStructures[5];  ///< The names of the columns of ThesisRow::v.

/// One thesis table: the experiment it shows, its number and its title.
struct Experiment { const char* id; const char* table; const char* title; };
extern const std::span<const Experiment> kTables;

/// One bench run, or the figures of one read back from its JSON file.
class Bench {
 public:
  Bench(const BenchOptions& o, std::ostream& log) : o_(o), log_(log) {}

  // bench_figures.cpp
  static Bench from_json(const std::string& path, std::ostream& log);
  static Bench from_json_text(const std::string& text, const std::string& path, std::ostream& log);

  // bench_report.cpp
  std::string markdown() const;
  std::string html() const;
  static void write_report(const std::string& json_path, const std::string& html_path, std::ostream& log);

  // bench_measure.cpp
  std::size_t run();

 private:
  // bench_measure.cpp
  void progress(const std::string& scene, const std::string& structure, const std::string& what);
  Figure& figure(const std::string& exp, const std::string& scene, const std::string& structure, const std::string& unit,
                 unsigned threads = 1, const std::string& param = "");
  /// f's repetitions: fn() o_.reps times after a warm-up.
  template <class Fn>
  void repeat(Figure& f, Fn&& fn) {
    fn();  // warm-up
    for (unsigned r = 0; r < o_.reps; ++r) f.reps.push_back(fn());
  }
  BuildConfig config(unsigned threads = 1) const;
  RenderSettings settings(unsigned threads) const;
  bool measure(const Scene& scene, const std::string& name, const std::string& structure);
  void render_after_updates(const Scene& scene, const std::string& name, const std::vector<std::string>& structures);

  /// The policies of the animation experiment (see policies()) and its render modes.
  static constexpr const char* kOurPolicies[] = {"1", "4", "auto", "async"};
  static constexpr const char* kAnimationModes[] = {"raycast", "ao"};
  static std::vector<std::string> policies(const std::string& structure, bool can_refit);
  /// One animation run's sums: update and render ms, and the structure's
  /// largest memory (node, reference and triangle bytes) over its frames.
  struct AnimationSums {
    double update_ms = 0, render_ms = 0, bytes = 0;
    double first_update_ms = 0;  ///< The first frame's (every mesh built).
    double rays = 0;             ///< Primary plus secondary rays over the animation.
  };
  AnimationSums animation_run(const Scene& scene, const std::string& structure, const std::string& mode,
                                          const std::string& policy, unsigned th, std::size_t frames) const;
  void animation(const Scene& scene, const std::string& name);
  // bench_motion.cpp (--motion-blur)
  void motion_blur(const Scene& scene, const std::string& name);
  void motion_tables(std::ostream& md) const;
  // bench_scale.cpp (--scale)
  void scale(const std::string& root);
  void scale_tables(std::ostream& md) const;
  /// The SVG plot of ns per triangle against the triangle count ("" without figures).
  std::string scale_chart() const;

  void rays_by_turns(const Scene& scene, const std::string& name, const std::vector<std::string>& structures);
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
  static double rate(const RenderContext& ctx, const std::vector<Ray>& rs, Mode mode, unsigned th);
  RaySets ray_sets(const RenderContext& ctx) const;
  void grid(const std::string& root);

  // bench_figures.cpp
  const Figure* find(const std::string& exp, const std::string& scene, const std::string& structure, unsigned threads = 1,
                     const std::string& param = "") const;
  double ratio(const Figure& f) const;
  void write_outputs();

  // bench_report.cpp
  static bool is_embree(const std::string& s);
  void animation_tables(std::ostream& md) const;
  /// Scenes of instances: their two levels against the flattened soup, ours and Embree's.
  void two_level_tables(std::ostream& md) const;
  /// Scenes of instances alone (the forest): first build, updates, Mrays/s and memory of each run.
  void forest_tables(std::ostream& md) const;
  static std::string num(double v);
  std::string cell(const Figure* f) const;
  void table(std::ostream& md, const std::string& exp, const std::string& title, unsigned threads = 1) const;
  void grid_tables(std::ostream& md) const;
  std::vector<std::pair<std::string, std::string>> charts() const;
  static std::string escape(const std::string& s);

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

}  // namespace atracer::bench_detail
