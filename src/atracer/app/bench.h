#pragma once
/// \file `atracer bench`: the thesis's experiments (tables 3.2-3.10) for chosen
/// scenes and structures, plus ray throughput for primary, shadow and
/// incoherent rays, written as Markdown tables laid out like the thesis's
/// (with the thesis's own figures beside ours), CSV and JSON with every raw
/// repetition, and SVG bar charts. Every figure is the median of repeated runs
/// after a warm-up, with its spread; ratios to a baseline structure are taken
/// from figures of the same run.
#include <iosfwd>
#include <string>
#include <vector>

#include "atracer/accel/config.h"

namespace atracer {

struct BenchOptions {
  std::vector<std::string> scenes = {"wooddoll", "kitchen", "exploding-dragon", "sponza"};
  std::vector<std::string> structures;  ///< Empty: every thesis structure, plus Embree when built.
  std::string baseline = "embree";      ///< --vs: ratios against this structure ("" for none).
  std::string grid_structure = "sbih2"; ///< Tables 3.8/3.9.
  std::string grid_scene;               ///< Default: the first scene.
  std::vector<unsigned> grid_bins = {16, 32, 64, 128, 256, 512, 1024};
  std::vector<unsigned> grid_mlt = {4, 8, 16, 32, 64, 128};
  std::vector<unsigned> threads = {1, 2};
  unsigned resolution = 512;
  unsigned reps = 5;
  unsigned frames = 8;                  ///< Frames per scene for the refit and render tables.
  std::string out_dir = "docs/results";
  std::string scene_root;
  bool quick = false;
  FourWaySplit split = BuildConfig{}.split;  ///< --split: sbih/sbih2's plane rule in every build.
  BuildQuality quality = BuildConfig{}.quality;  ///< --quality: how bvh, bvh8 and sbvh build (auto: high for two-level static meshes).
  /// --animation: instead of the thesis's tables, whole animations (update +
  /// render per frame, up to animation_frames frames a scene) for each
  /// structure under -fpb 1, -fpb 4 and -fpb auto, raycast and AO, against
  /// Embree's best mode; written as bench-animation.*.
  bool animation = false;
  unsigned animation_frames = 100;
  /// --motion-blur: instead of the thesis's tables, motion-blur rays
  /// (mblur_primary_mrays, mblur_shadow_mrays, mblur_diffuse_mrays) and
  /// builds of the structures that blur against Embree's motion blur, and a
  /// blurred frame against its sub-frames; scenes default to the exploding
  /// dragon, robots and wooddoll; written as bench-motion-blur.*.
  bool motion_blur = false;
  /// --scale (issue 46): instead of the thesis's tables, each scene's mesh
  /// subdivided to each of scale_sizes triangles, and per size the cold and
  /// median builds, ns per triangle, the build's peak RSS and primary
  /// Mrays/s of each structure against Embree, at each thread count;
  /// scenes default to the dragon and the marbles, structures to bvh8;
  /// written as bench-scale.* with an SVG plot of ns per triangle.
  bool scale = false;
  std::vector<std::size_t> scale_sizes = {100000, 1000000, 4000000, 16000000};
  /// --quick: every table on wooddoll, hand, toasters, kitchen, exploding-dragon and
  /// sponza at 256x256, 3 runs, 4 frames and a 3x3 grid: under five minutes on 2 cores.
  void apply_quick();
};

/// Parses `atracer bench` arguments (after the word `bench`); throws UsageError.
BenchOptions parse_bench_options(const std::vector<std::string>& args);
std::string bench_usage();
/// Runs the benchmark; progress goes to `log`. Returns the number of figures measured.
std::size_t run_bench(const BenchOptions& options, std::ostream& log);
/// `atracer report FILE.json [-o FILE.html]`: the self-contained HTML page
/// (tables and SVG charts) of a bench JSON file. Throws Error for a file that
/// is not a bench file.
void write_bench_report(const std::string& json_path, const std::string& html_path, std::ostream& log);
/// The report's HTML from a bench JSON text (`source` names it in errors); for
/// the fuzz target and callers that hold the JSON already. Throws Error.
std::string bench_report_html(const std::string& json_text, const std::string& source, std::ostream& log);

}  // namespace atracer
