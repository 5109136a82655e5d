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
#include "atracer/scene/obj_loader.h"
#include "atracer/scene/ply_loader.h"
#include "atracer/util/error.h"

namespace atracer {
namespace {

const std::string kShared = ATRACER_SOURCE_DIR "/../shared/scenes";

/// A grid mesh of about `triangles` triangles as OBJ, faces `f a b c` or `f a/a b/b c/c`.
/// The generated files are kept between runs in a folder of this user's own
/// (mode 0700; refused if another user made it, or made it a link): a fixed
/// name in /tmp could be a planted link.
std::filesystem::path private_dir() {
  std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("atracer_load_bench." + std::to_string(::geteuid()));
  ::mkdir(dir.c_str(), 0700);
  struct stat st{};
  if (::lstat(dir.c_str(), &st) != 0 || !S_ISDIR(st.st_mode) || st.st_uid != ::geteuid() || (st.st_mode & 077))
    throw Error(dir.string() + ": not a private folder of this user's own");
  return dir;
}

std::string grid_obj(std::size_t triangles, bool slashes) {
  const std::filesystem::path dir = private_dir();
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

/// A wavy grid of about `triangles` triangles as an exporter writes it: six
/// decimals a coordinate, `f a b c` faces (the 6.4M-triangle one is 280 MB).
std::string wavy_obj(std::size_t triangles) {
  std::string file = private_dir() / ("wavy_" + std::to_string(triangles) + ".obj");
  if (std::filesystem::exists(file)) return file;
  std::FILE* f = std::fopen(file.c_str(), "w");
  if (!f) throw Error(file + ": cannot write");
  const std::size_t n = static_cast<std::size_t>(std::sqrt(static_cast<double>(triangles) / 2.0)) + 1;
  for (std::size_t y = 0; y <= n; ++y)
    for (std::size_t x = 0; x <= n; ++x)
      std::fprintf(f, "v %.6f %.6f %.6f\n", static_cast<double>(x) * 0.013, static_cast<double>(y) * 0.013,
                   std::sin(static_cast<double>(x) * 0.1) * std::cos(static_cast<double>(y) * 0.07));
  for (std::size_t y = 0; y < n; ++y)
    for (std::size_t x = 0; x < n; ++x) {
      const std::size_t a = y * (n + 1) + x + 1, b = a + 1, c = a + n + 1, d = c + 1;
      std::fprintf(f, "f %zu %zu %zu\nf %zu %zu %zu\n", a, b, d, a, d, c);
    }
  std::fclose(f);
  return file;
}

/// The same wavy grid as a binary little-endian PLY (float x y z, uchar-int faces).
std::string wavy_ply(std::size_t triangles) {
  std::string file = private_dir() / ("wavy_" + std::to_string(triangles) + ".ply");
  if (std::filesystem::exists(file)) return file;
  const std::size_t n = static_cast<std::size_t>(std::sqrt(static_cast<double>(triangles) / 2.0)) + 1;
  std::ofstream f(file, std::ios::binary);
  f << "ply\nformat binary_little_endian 1.0\nelement vertex " << (n + 1) * (n + 1)
    << "\nproperty float x\nproperty float y\nproperty float z\nelement face " << 2 * n * n
    << "\nproperty list uchar int vertex_indices\nend_header\n";
  for (std::size_t y = 0; y <= n; ++y)
    for (std::size_t x = 0; x <= n; ++x) {
      const float v[3] = {static_cast<float>(x) * 0.013f, static_cast<float>(y) * 0.013f,
                          static_cast<float>(std::sin(static_cast<double>(x) * 0.1) * std::cos(static_cast<double>(y) * 0.07))};
      f.write(reinterpret_cast<const char*>(v), sizeof v);
    }
  for (std::size_t y = 0; y < n; ++y)
    for (std::size_t x = 0; x < n; ++x) {
      const auto a = static_cast<std::int32_t>(y * (n + 1) + x), b = a + 1, c = a + static_cast<std::int32_t>(n) + 1, d = c + 1;
      const std::int32_t tris[2][3] = {{a, b, d}, {a, d, c}};
      for (const auto& t : tris) {
        const char three = 3;
        f.write(&three, 1);
        f.write(reinterpret_cast<const char*>(t), sizeof t);
      }
    }
  return file;
}

/// Binary PLY ingest in MB/s through the fast path and the generic reader
/// (the baseline, in the same run): issue 46's bar is 1 GB/s.
void ply_ingest(benchmark::State& state, PlyReader reader) {
  const std::string path = wavy_ply(static_cast<std::size_t>(state.range(0)));
  const auto bytes = static_cast<double>(std::filesystem::file_size(path));
  for (auto _ : state) {  // NOLINT(clang-analyzer-deadcode.DeadStores): Google Benchmark's loop idiom
    const Scene s = load_ply(path, reader);
    benchmark::DoNotOptimize(s.indices.data());
  }
  state.counters["MB/s"] = benchmark::Counter(bytes * 1e-6, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["MB"] = bytes * 1e-6;
}
void BM_PlyIngestFast(benchmark::State& s) { ply_ingest(s, PlyReader::fast); }
void BM_PlyIngestGeneric(benchmark::State& s) { ply_ingest(s, PlyReader::generic); }

/// OBJ ingest in MB/s through the fast path and through tinyobjloader (the
/// baseline, in the same run): issue 46's bar is 200 MB/s on two cores.
void ingest(benchmark::State& state, ObjReader reader) {
  const std::string path = wavy_obj(static_cast<std::size_t>(state.range(0)));
  const auto bytes = static_cast<double>(std::filesystem::file_size(path));
  for (auto _ : state) {  // NOLINT(clang-analyzer-deadcode.DeadStores): Google Benchmark's loop idiom
    const Scene s = load_obj_sequence({path}, reader);
    benchmark::DoNotOptimize(s.indices.data());
  }
  state.counters["MB/s"] = benchmark::Counter(bytes * 1e-6, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["MB"] = bytes * 1e-6;
}
void BM_ObjIngestFast(benchmark::State& s) { ingest(s, ObjReader::fast); }
void BM_ObjIngestTinyobjloader(benchmark::State& s) { ingest(s, ObjReader::tinyobjloader); }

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
BENCHMARK(BM_PlyIngestFast)->Arg(1600000)->Arg(6400000)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_PlyIngestGeneric)->Arg(1600000)->Arg(6400000)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_ObjIngestFast)->Arg(1600000)->Arg(6400000)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_ObjIngestTinyobjloader)->Arg(1600000)->Arg(6400000)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace atracer

BENCHMARK_MAIN();
