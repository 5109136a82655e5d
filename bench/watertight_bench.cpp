// Watertight benchmark (issue 15): what --watertight costs and what it buys.
//
// Speed: for each scene and structure, primary (closest-hit) and shadow
// (any-hit) rays traced with Moeller-Trumbore and with the watertight test,
// in interleaved pairs after a warm-up; the ratio is the median over --reps
// pairs of (watertight time / Moeller-Trumbore time), so machine noise hits
// both alike.
// Leaks: the probe rays of watertight_test (aimed at the vertices and edges of
// closed meshes) traced with both tests by every structure.
//
// usage: watertight_bench [--scenes a,b] [--structures x,y] [--res N] [--reps N] [--scene-root DIR]
#include <algorithm>
#include <cstdio>
#include <sstream>
#include <string>
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/render/renderer.h"
#include "atracer/scene/catalog.h"
#include "atracer/scene/procedural.h"
#include "atracer/util/timer.h"
#include "bench_util.h"

using namespace atracer;
using bench::median;
using bench::split;

namespace {

template <class Fn>
double ms(Fn&& fn) {
  const Timer t;
  fn();
  return t.ms();
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> scenes = {"bunny", "dragon", "kitchen"};
  std::vector<std::string> structures;
  unsigned res = 384;
  int reps = 7;
  std::string root = default_scene_root();
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) { std::fprintf(stderr, "%s needs a value\n", a.c_str()); std::exit(2); }
      return argv[++i];
    };
    if (a == "--scenes") scenes = split(next());
    else if (a == "--structures") structures = split(next());
    else if (a == "--res") res = static_cast<unsigned>(std::stoul(next()));
    else if (a == "--reps") reps = std::stoi(next());
    else if (a == "--scene-root") root = next();
    else { std::fprintf(stderr, "unknown option %s\n", a.c_str()); return 2; }
  }
  if (structures.empty())
    for (const auto& n : accel_names())
      if (n != "brute" && n != "embree-low" && n != "embree-high") structures.push_back(n);

  std::printf("## Speed: watertight / Moeller-Trumbore time (median of %d interleaved pairs, 1 thread, %ux%u)\n\n", reps, res, res);
  std::printf("| scene | structure | MT primary Mrays/s | WT primary Mrays/s | WT/MT primary | MT shadow Mrays/s | WT shadow Mrays/s | WT/MT shadow |\n");
  std::printf("|---|---|---|---|---|---|---|---|\n");
  for (const auto& scene_name : scenes) {
    Scene scene;
    try {
      scene = Catalog::builtin().load(scene_name, root);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "skipping %s: %s\n", scene_name.c_str(), e.what());
      continue;
    }
    const FrameData frame(scene, 0);
    const SceneView view = frame.view();
    const std::vector<Ray> primary = bench::primary_rays(scene, res);
    const std::vector<Ray> shadow = bench::shadow_rays(scene, view, primary);
    for (const auto& name : structures) {
      auto mt = make_accel(name), wt = make_accel(name);
      BuildConfig c;
      build_structure(*mt, view, c);
      c.watertight = true;
      build_structure(*wt, view, c);
      std::size_t sink = 0;
      auto cast = [&](const Accel& a) {
        for (const Ray& r0 : primary) {
          Ray r = r0;
          Hit h;
          sink += a.intersect(r, h) ? 1 : 0;
        }
      };
      auto occlude = [&](const Accel& a) {
        for (const Ray& r : shadow) sink += a.occluded(r) ? 1 : 0;
      };
      cast(*mt); cast(*wt); occlude(*mt); occlude(*wt);  // warm-up
      std::vector<double> tp_mt, tp_wt, ts_mt, ts_wt, rp, rs;
      for (int k = 0; k < reps; ++k) {
        tp_mt.push_back(ms([&] { cast(*mt); }));
        tp_wt.push_back(ms([&] { cast(*wt); }));
        ts_mt.push_back(ms([&] { occlude(*mt); }));
        ts_wt.push_back(ms([&] { occlude(*wt); }));
        rp.push_back(tp_wt.back() / tp_mt.back());
        rs.push_back(ts_wt.back() / ts_mt.back());
      }
      auto mrays = [](std::size_t n, double t) { return static_cast<double>(n) / (t * 1000.0); };
      std::printf("| %s | %s | %.2f | %.2f | %.3f | %.2f | %.2f | %.3f |\n", scene_name.c_str(), name.c_str(),
                  mrays(primary.size(), median(tp_mt)), mrays(primary.size(), median(tp_wt)), median(rp),
                  mrays(shadow.size(), median(ts_mt)), mrays(shadow.size(), median(ts_wt)), median(rs));
      std::fflush(stdout);
      if (sink == 0) std::fprintf(stderr, "(no hits)\n");
    }
  }

  std::printf("\n## Leaks: probe rays aimed at shared vertices and edges (watertight_test's set)\n\n");
  std::printf("| mesh | triangles | rays | structure | MT leaks | MT leak rate | WT leaks |\n|---|---|---|---|---|---|---|\n");
  std::vector<std::string> leak_structures = structures;
  leak_structures.insert(leak_structures.begin(), "brute");
  for (const auto& [kind, level] : std::vector<std::pair<std::string, unsigned>>{{"icosphere", 4}, {"torus", 12}, {"cube", 10}}) {
    const Scene mesh = make_closed_mesh(kind, level);
    const std::vector<Ray> rays = closed_mesh_probe_rays(kind, mesh, 60, 15);
    const FrameData f(mesh, 0);
    for (const auto& name : leak_structures) {
      std::size_t leaks[2] = {0, 0};
      for (int w = 0; w < 2; ++w) {
        auto a = make_accel(name);
        BuildConfig c;
        c.watertight = w == 1;
        build_structure(*a, f.view(), c);
        for (const Ray& r0 : rays) {
          Ray r = r0;
          Hit h;
          if (!a->intersect(r, h) || !(h.t <= 1.0f + 1e-3f)) ++leaks[w];
        }
      }
      std::printf("| %s | %zu | %zu | %s | %zu | %.3f%% | %zu |\n", kind.c_str(), mesh.triangle_count(), rays.size(), name.c_str(),
                  leaks[0], 100.0 * static_cast<double>(leaks[0]) / static_cast<double>(rays.size()), leaks[1]);
      std::fflush(stdout);
    }
  }
  return 0;
}
