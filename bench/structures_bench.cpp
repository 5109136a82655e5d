// Structure benchmark (issue: the thesis's structures): for each scene and
// structure, build ms, refit ms (warm; and after the frame's positions are
// evaluated again, as in an animation), primary, shadow, AO and diffuse
// Mrays/s, camera and shadow rays in packets (the batch calls), nodes visited and
// triangles tested per ray, bytes per triangle, and the ratio to Embree's
// rtcIntersect1 measured in the same run. Medians of --reps runs after one
// warm-up; single thread unless --threads is given (builds and rays alike).
//
// usage: structures_bench [--scenes a,b] [--structures x,y] [--res N] [--reps N]
//                         [--threads N] [--scene-root DIR] [--mlt N] [--bins N] [--split RULE]
//                         [--sah-leaves] [--sah-kt X] [--leaf-layout copy|index]
//                         [--quality medium|high|auto]
#include <algorithm>
#include <cstdio>
#include <cstring>
#include <sstream>
#include <string>
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/render/renderer.h"
#include "atracer/scene/catalog.h"
#include "atracer/util/parallel.h"
#include "atracer/util/timer.h"
#include "bench_util.h"

using namespace atracer;
using bench::median;
using bench::split;

namespace {

/// Times fn `reps` times after one warm-up; returns the median ms and writes the spread (max - min).
template <class Fn>
double time_ms(int reps, Fn&& fn, double* spread = nullptr) {
  fn();
  std::vector<double> t;
  for (int i = 0; i < reps; ++i) {
    const Timer timer;
    fn();
    t.push_back(timer.ms());
  }
  if (spread) *spread = *std::max_element(t.begin(), t.end()) - *std::min_element(t.begin(), t.end());
  return median(t);
}

/// Traces `rays` with `accel` on `threads` threads in chunks of 4096 rays
/// (whole 4x4 blocks, for the packet columns): one ray at a time, closest or
/// any hit, or through the batch calls.
void cast(const Accel& accel, const std::vector<Ray>& rays, bool any, bool batch, unsigned threads) {
  constexpr std::size_t kChunk = 4096;
  parallel_for((rays.size() + kChunk - 1) / kChunk, threads, [&](std::size_t c, unsigned) {
    const std::size_t begin = c * kChunk, end = std::min(rays.size(), (c + 1) * kChunk);
    if (batch) {
      thread_local std::vector<Ray> r;
      thread_local std::vector<Hit> h;
      thread_local std::vector<std::uint8_t> o;
      r.assign(rays.begin() + static_cast<std::ptrdiff_t>(begin), rays.begin() + static_cast<std::ptrdiff_t>(end));
      h.resize(r.size());
      o.resize(r.size());
      if (any) accel.occluded_batch(r, o);
      else accel.intersect_batch(r, h);
      return;
    }
    for (std::size_t i = begin; i < end; ++i) {
      if (any) {
        accel.occluded(rays[i], nullptr);
      } else {
        Ray r = rays[i];
        Hit h;
        accel.intersect(r, h, nullptr);
      }
    }
  });
}

struct Row {
  std::string scene, structure;
  double build = 0, refit = -1, refit_loaded = -1, primary = 0, primary_spread = 0, shadow = 0, nodes = 0, tris = 0, bytes_per_tri = 0;
  double ao = 0, diffuse = 0, packet = 0, packet_shadow = 0;  ///< Mrays/s
  double ratio = 0;  ///< Median over interleaved pairs of (this structure's / Embree's primary time).
};

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> scenes = {"wooddoll", "bunny", "dragon"};
  std::vector<std::string> structures;
  unsigned res = 512, threads = 1, mlt = 16, bins = 8;
  int reps = 5;
  FourWaySplit split_rule = BuildConfig{}.split;  // the library default unless --split
  bool sah_leaves = false;
  LeafLayout leaf_layout = LeafLayout::copy;
  float sah_kt = 1.0f;  // K_T (the visit rule's child cost scales with it)
  BuildQuality quality = BuildQuality::automatic;  // the library default (BuildConfig::quality) unless --quality
  std::string root = default_scene_root();
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) { std::fprintf(stderr, "%s needs a value\n", a.c_str()); std::exit(2); }
      return argv[++i];
    };
    if (a == "--help" || a == "-h") {
      std::printf(
          "usage: structures_bench [--scenes a,b] [--structures x,y] [--res N] [--reps N]\n"
          "                        [--threads N] [--scene-root DIR] [--mlt N] [--bins N] [--split RULE]\n"
          "                        [--sah-leaves] [--sah-kt X] [--leaf-layout copy|index]\n"
          "                        [--quality medium|high|auto]\n"
          "Prints one table row per scene and structure: build, refit and refit-after-load ms;\n"
          "primary, shadow, AO, diffuse, packet and packet-shadow Mrays/s; nodes and triangles per\n"
          "primary ray; bytes per triangle; the primary rays' ratio to Embree's in the same run.\n"
          "Defaults: --scenes wooddoll,bunny,dragon, every structure but brute, embree-low and\n"
          "embree-high, --res 512, --reps 5, --threads 1.\n");
      return 0;
    }
    if (a == "--scenes") scenes = split(next());
    else if (a == "--structures") structures = split(next());
    else if (a == "--res") res = static_cast<unsigned>(std::stoul(next()));
    else if (a == "--reps") reps = std::stoi(next());
    else if (a == "--threads") threads = static_cast<unsigned>(std::stoul(next()));
    else if (a == "--scene-root") root = next();
    else if (a == "--mlt") mlt = static_cast<unsigned>(std::stoul(next()));
    else if (a == "--bins") bins = static_cast<unsigned>(std::stoul(next()));
    else if (a == "--split") {
      const std::string v = next();
      if (!parse_four_way_split(v, split_rule)) { std::fprintf(stderr, "--split: %s\n", kFourWaySplitNames); return 2; }
    }
    else if (a == "--sah-leaves") sah_leaves = true;
    else if (a == "--sah-kt") sah_kt = std::stof(next());
    else if (a == "--leaf-layout") {
      if (!parse_leaf_layout(next(), leaf_layout)) { std::fprintf(stderr, "--leaf-layout: copy or index\n"); return 2; }
    }
    else if (a == "--quality") {
      if (!parse_build_quality(next(), quality)) { std::fprintf(stderr, "--quality: medium, high or auto\n"); return 2; }
    }
    else { std::fprintf(stderr, "unknown option %s (--help lists them)\n", a.c_str()); return 2; }
  }
  if (structures.empty())
    for (const auto& n : accel_names())
      if (n != "brute" && n != "embree-low" && n != "embree-high") structures.push_back(n);
  const bool have_embree = std::find(structures.begin(), structures.end(), "embree") != structures.end();

  std::vector<Row> rows;
  std::unique_ptr<Accel> embree_ref;
  if (have_embree) embree_ref = make_accel("embree");
  for (const auto& scene_name : scenes) {
    Scene scene;
    try {
      scene = Catalog::builtin().load(scene_name, root);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "skipping %s: %s\n", scene_name.c_str(), e.what());
      continue;
    }
    const FrameData f0(scene, 0), f1(scene, std::min<std::size_t>(1, scene.frame_count() - 1));
    const SceneView view = f0.view();
    const std::vector<Ray> primary = bench::primary_rays(scene, res);
    const std::vector<Ray> shadow = bench::shadow_rays(scene, view, primary);
    std::vector<Ray> ao, diffuse;
    bench::bounce_rays(scene, view, primary, ao, diffuse);
    const std::vector<Ray> blocked = bench::blocked_rays(primary, res);
    const std::vector<Ray> blocked_shadow = bench::shadow_rays(scene, view, blocked);
    std::fprintf(stderr, "%s: %zu triangles, %zu primary rays, %zu shadow rays\n", scene_name.c_str(),
                 scene.triangle_count(), primary.size(), shadow.size());
    for (const auto& name : structures) {
      std::unique_ptr<Accel> accel;
      try {
        accel = make_accel(name);
      } catch (const std::exception& e) {
        std::fprintf(stderr, "skipping %s: %s\n", name.c_str(), e.what());
        continue;
      }
      Row row;
      row.scene = scene_name;
      row.structure = name;
      BuildConfig config;
      config.max_leaf = mlt;
      config.bins = bins;
      config.threads = threads;  // build threads follow --threads
      config.split = split_rule;
      config.sah_leaves = sah_leaves;
      config.cost_traversal = sah_kt;
      config.leaf_layout = leaf_layout;
      config.quality = quality;
      row.build = time_ms(reps, [&] { accel->build(view, config); });
      if (accel->supports_refit()) {
        row.refit = time_ms(reps, [&] { accel->refit(f1.view()); accel->refit(view); }) / 2;
        // As `atracer bench` and an animation time it: the frame's positions
        // are evaluated again just before each refit (outside the timer).
        FrameData moving(scene, 0);
        std::vector<double> t;
        for (int i = 0; i <= reps; ++i) {
          moving.load(scene, static_cast<std::size_t>(i + 1) % std::min<std::size_t>(4, scene.frame_count()));
          const Timer timer;
          accel->refit(moving.view());
          if (i > 0) t.push_back(timer.ms());
        }
        row.refit_loaded = median(t);
      }
      accel->build(view, config);
      auto cast_primary = [&] { cast(*accel, primary, false, false, threads); };
      row.primary = static_cast<double>(primary.size()) / (time_ms(reps, cast_primary, &row.primary_spread) * 1000.0);
      if (embree_ref) {
        // Ratio from interleaved runs: each pair measures both on the same machine state.
        embree_ref->build(view, config);
        auto cast_embree = [&] { cast(*embree_ref, primary, false, false, threads); };
        std::vector<double> ratios;
        for (int k = 0; k < reps; ++k) {
          const double te = time_ms(1, cast_embree), ts = time_ms(1, cast_primary);
          ratios.push_back(te / ts);
        }
        row.ratio = median(ratios);
      }
      row.primary_spread *= row.primary / (static_cast<double>(primary.size()) / (row.primary * 1000.0));
      // Mrays/s of a ray set: one by one (closest or any hit), or the camera
      // rays in 4x4 blocks and their shadow rays through the batch calls.
      auto mrays = [&](const std::vector<Ray>& rs, bool any, bool batch) {
        return rs.empty() ? 0.0
                          : static_cast<double>(rs.size()) /
                                (time_ms(reps, [&] { cast(*accel, rs, any, batch, threads); }) * 1000.0);
      };
      row.shadow = mrays(shadow, true, false);
      row.ao = mrays(ao, true, false);
      row.diffuse = mrays(diffuse, false, false);
      row.packet = mrays(blocked, false, true);
      row.packet_shadow = mrays(blocked_shadow, true, true);
      TraversalStats st;
      for (const Ray& r0 : primary) { Ray r = r0; Hit h; accel->intersect(r, h, &st); }
      row.nodes = static_cast<double>(st.nodes_visited) / static_cast<double>(st.rays);
      row.tris = static_cast<double>(st.tris_tested) / static_cast<double>(st.rays);
      row.bytes_per_tri = static_cast<double>(accel->memory().total()) / static_cast<double>(scene.triangle_count());
      rows.push_back(row);
      std::fprintf(stderr, "  %-8s build %.2f ms, primary %.2f Mrays/s\n", name.c_str(), row.build, row.primary);
    }
  }
  std::printf("| scene | structure | build ms | refit ms | refit after load ms | primary Mrays/s | shadow Mrays/s | nodes/ray | tris/ray | bytes/tri "
              "| ao Mrays/s | diffuse Mrays/s | packet Mrays/s | packet shadow Mrays/s |%s\n",
              have_embree ? " primary vs embree |" : "");
  std::printf("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|%s\n", have_embree ? "---|" : "");
  for (const Row& r : rows) {
    auto refit_cell = [](double ms) {  // negative: the structure cannot refit
      char cell[32];
      if (ms < 0) std::snprintf(cell, sizeof cell, "rebuild");
      else std::snprintf(cell, sizeof cell, "%.3f", ms);  // small scenes refit in tens of microseconds
      return std::string(cell);
    };
    std::printf("| %s | %s | %.2f | %s | %s | %.2f | %.2f | %.1f | %.1f | %.1f |", r.scene.c_str(), r.structure.c_str(),
                r.build, refit_cell(r.refit).c_str(), refit_cell(r.refit_loaded).c_str(), r.primary, r.shadow, r.nodes,
                r.tris, r.bytes_per_tri);
    std::printf(" %.2f | %.2f | %.2f | %.2f |", r.ao, r.diffuse, r.packet, r.packet_shadow);
    if (have_embree) std::printf(" %.2fx |", r.ratio);
    std::printf("\n");
  }
  std::printf("\n%u x %u primary rays from the catalog camera, shadow rays to the point light from each hit, 4 AO rays "
              "(a quarter of the scene's diagonal) and one diffuse bounce per hit, the camera rays in 4x4 pixel blocks "
              "through intersect_batch and their shadow rays through occluded_batch (the packet columns); "
              "%u thread(s); mlt %u, bins %u; medians of %d runs after a warm-up. embree = Embree %s, medium build quality, "
              "rtcIntersect1/rtcOccluded1 (rtcIntersect16/rtcOccluded16 in the packet columns). 'primary vs embree' is the median over %d interleaved pairs of Embree's time "
              "over this structure's on the same rays (above 1: faster than Embree). nodes/ray and tris/ray from a "
              "counted pass (Embree reports none).\n",
              res, res, threads, mlt, bins, reps, "3.13.5", reps);
  return 0;
}
