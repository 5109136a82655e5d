// Google Benchmark: scene loading in triangles per second (issue 14, item 7:
// the OBJ pre-check searched the whole rest of the file for '/' at every face
// corner, so files without slashes loaded in quadratic time). Real scenes from
// ../shared/scenes when present, and a generated mesh written both with and
// without slashes: the two must load at about the same rate.
#include <benchmark/benchmark.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "atracer/scene/catalog.h"
#include "atracer/util/error.h"

namespace atracer {
namespace {

const std::string kShared = ATRACER_SOURCE_DIR "/../shared/scenes";

/// A grid mesh of about `triangles` triangles as OBJ, faces `f a b c` or `f a/a b/b c/c`.
std::string grid_obj(std::size_t triangles, bool slashes) {
  // Kept between runs in a folder of this user's own (mode 0700; refused if
  // another user made it, or made it a link): a fixed name in /tmp could be a planted link.
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("atracer_load_bench." + std::to_string(::geteuid()));
  ::mkdir(dir.c_str(), 0700);
  struct stat st{};
  if (::lstat(dir.c_str(), &st) != 0 || !S_ISDIR(st.st_mode) || st.st_uid != ::geteuid() || (st.st_mode & 077))
    throw Error(dir.string() + ": not a private folder of this user's own");
  std::string path = (dir / ("grid_" + std::to_string(triangles) + (slashes ? "_slash.obj" : "_plain.obj"))).string();
  if (std::filesystem::exists(path)) return path;
  std::ofstream f(path);
  const std::size_t n = static_cast<std::size_t>(std::sqrt(static_cast<double>(triangles) / 2.0)) + 1;
  for (std::size_t y = 0; y <= n; ++y)
    for (std::size_t x = 0; x <= n; ++x) f << "v " << x << " " << y << " " << (x * y) % 7 << "\n";
  if (slashes) f << "vt 0 0\n";
  auto corner = [&](std::size_t v) { return slashes ? std::to_string(v) + "/1" : std::to_string(v); };
  for (std::size_t y = 0; y < n; ++y)
    for (std::size_t x = 0; x < n; ++x) {
      const std::size_t a = y * (n + 1) + x + 1, b = a + 1, c = a + n + 1, d = c + 1;
      f << "f " << corner(a) << " " << corner(b) << " " << corner(d) << "\n";
      f << "f " << corner(a) << " " << corner(d) << " " << corner(c) << "\n";
    }
  return path;
}

void load(benchmark::State& state, const std::string& path, bool catalog) {
  if (!std::filesystem::exists(catalog ? kShared : path)) {
    state.SkipWithError(("missing " + path).c_str());
    return;
  }
  std::size_t tris = 0;
  for (auto _ : state) {  // NOLINT(clang-analyzer-deadcode.DeadStores): Google Benchmark's loop idiom
    const Scene s = catalog ? Catalog::builtin().load(path, kShared) : load_scene_path(path);
    tris = s.triangle_count();
    benchmark::DoNotOptimize(tris);
  }
  state.counters["Mtris/s"] = benchmark::Counter(static_cast<double>(tris) * 1e-6, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["triangles"] = static_cast<double>(tris);
}

void BM_Dragon(benchmark::State& s) { load(s, kShared + "/dragon-100k/dragon.obj", false); }
void BM_Sponza(benchmark::State& s) { load(s, kShared + "/sponza-dabrovic/sponza.obj", false); }
void BM_Kitchen(benchmark::State& s) { load(s, "kitchen", true); }
void BM_Horse(benchmark::State& s) { load(s, kShared + "/horse-cyberware/horse.ply", false); }
void BM_GridPlain(benchmark::State& s) { load(s, grid_obj(static_cast<std::size_t>(s.range(0)), false), false); }
void BM_GridSlashes(benchmark::State& s) { load(s, grid_obj(static_cast<std::size_t>(s.range(0)), true), false); }

BENCHMARK(BM_Dragon)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Sponza)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Kitchen)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Horse)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_GridPlain)->Arg(150000)->Arg(600000)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_GridSlashes)->Arg(150000)->Arg(600000)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace atracer

BENCHMARK_MAIN();
