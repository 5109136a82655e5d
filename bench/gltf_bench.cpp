// Google Benchmark (issue 45): a skinned glTF character scaled up to about
// 1M vertices (a tube of 1000 rings of 1000 vertices, normals, skinned to a
// chain of 32 bones, two influences a vertex; one animation that bends
// every bone), written as one .glb in a private temp folder.
//   BM_GlbLoad             load_gltf of the .glb: bytes/s is its MB/s.
//   BM_Skin/T              skinning positions and normals, T threads: items/s is vertices/s.
//   BM_SkinRefit/S/T       skinning, then refitting structure S (0 bvh8, 1 embree-low: Embree's
//                          refit quality, the baseline) to the new positions, T threads.
// Run: ./build/release/gltf_bench --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "atracer/accel/accel.h"
#include "atracer/scene/gltf_deform.h"
#include "atracer/scene/gltf_loader.h"
#include "atracer/scene/instancing.h"
#include "atracer/util/error.h"
#include "gltf_writer.h"

namespace atracer {
namespace {

constexpr int kRings = 1000, kSides = 1000, kBones = 32;

/// The character's .glb, written once (in a folder of this user's own, mode 0700).
std::string character_glb() {
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / ("atracer_gltf_bench." + std::to_string(::geteuid()));
  ::mkdir(dir.c_str(), 0700);
  struct stat st{};
  if (::lstat(dir.c_str(), &st) != 0 || !S_ISDIR(st.st_mode) || st.st_uid != ::geteuid() || (st.st_mode & 077))
    throw Error(dir.string() + ": not a private folder of this user's own");
  std::string path = (dir / "character_1m.glb").string();
  if (std::filesystem::exists(path)) return path;
  const std::size_t n = static_cast<std::size_t>(kRings) * kSides;
  std::vector<float> pos, nrm, weights;
  std::vector<std::uint8_t> joints;
  pos.reserve(3 * n);
  nrm.reserve(3 * n);
  const float height = 10, per_bone = height / kBones;
  for (int r = 0; r < kRings; ++r)
    for (int s = 0; s < kSides; ++s) {
      const float a = 6.2831853f * static_cast<float>(s) / kSides, y = height * static_cast<float>(r) / (kRings - 1);
      pos.insert(pos.end(), {0.5f * std::cos(a), y, 0.5f * std::sin(a)});
      nrm.insert(nrm.end(), {std::cos(a), 0, std::sin(a)});
      const float b = std::min(y / per_bone, static_cast<float>(kBones) - 1.001f);
      const auto j = static_cast<std::uint8_t>(b);
      const float f = b - static_cast<float>(j);
      joints.insert(joints.end(), {j, static_cast<std::uint8_t>(std::min(j + 1, kBones - 1)), 0, 0});
      weights.insert(weights.end(), {1 - f, f, 0, 0});
    }
  std::vector<std::uint32_t> idx;
  idx.reserve(6 * n);
  for (int r = 0; r + 1 < kRings; ++r)
    for (int s = 0; s < kSides; ++s) {
      const auto a = static_cast<std::uint32_t>(r * kSides + s), b = static_cast<std::uint32_t>(r * kSides + (s + 1) % kSides);
      idx.insert(idx.end(), {a, a + kSides, b, b, a + kSides, b + kSides});
    }
  std::vector<float> ibm, times = {0, 1}, turns;
  nlohmann::json nodes = nlohmann::json::array({{{"mesh", 0}, {"skin", 0}}});
  nlohmann::json skin_joints = nlohmann::json::array(), channels = nlohmann::json::array();
  for (int b = 0; b < kBones; ++b) {
    const float m[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, -per_bone * static_cast<float>(b), 0, 1};
    ibm.insert(ibm.end(), m, m + 16);
    nlohmann::json node = {{"translation", {0, b == 0 ? 0.0f : per_bone, 0}}};
    if (b + 1 < kBones) node["children"] = {b + 2};
    nodes.push_back(node);
    skin_joints.push_back(b + 1);
    channels.push_back({{"sampler", 0}, {"target", {{"node", b + 1}, {"path", "rotation"}}}});
  }
  turns = {0, 0, 0, 1, 0, 0, 0.0998f, 0.995f};  // each bone turns about 11.5 degrees over 1 s
  test::GltfFile g;  // the tests' writer (tests/gltf_writer.h)
  g.doc["scene"] = 0;
  g.doc["scenes"] = {{{"nodes", {0, 1}}}};
  g.doc["nodes"] = nodes;
  const int p = g.floats(pos, "VEC3", 3), nm = g.floats(nrm, "VEC3", 3), w = g.floats(weights, "VEC4", 4), inv = g.floats(ibm, "MAT4", 16);
  const int j = g.accessor(g.view(joints.data(), joints.size()), 5121, n, "VEC4");
  const int ix = g.accessor(g.view(idx.data(), idx.size() * 4), 5125, idx.size(), "SCALAR");
  const int in = g.floats(times, "SCALAR", 1), out = g.floats(turns, "VEC4", 4);
  g.doc["meshes"] = {{{"primitives", {{{"attributes", {{"POSITION", p}, {"NORMAL", nm}, {"JOINTS_0", j}, {"WEIGHTS_0", w}}}, {"indices", ix}}}}}};
  g.doc["skins"] = {{{"joints", skin_joints}, {"inverseBindMatrices", inv}}};
  g.doc["animations"] = {{{"samplers", {{{"input", in}, {"output", out}}}}, {"channels", channels}}};
  const std::string part = g.write_glb(dir.string(), "character_1m.part");
  std::filesystem::rename(part, path);
  return path;
}

const Scene& character() {
  static const Scene s = load_gltf(character_glb());
  return s;
}

void BM_GlbLoad(benchmark::State& state) {
  const std::string path = character_glb();
  const auto bytes = static_cast<std::int64_t>(std::filesystem::file_size(path));
  for (auto _ : state) {  // NOLINT(clang-analyzer-deadcode.DeadStores): Google Benchmark's loop idiom
    const Scene s = load_gltf(path);
    benchmark::DoNotOptimize(s.instancing.get());
  }
  state.SetBytesProcessed(bytes * static_cast<std::int64_t>(state.iterations()));
}

const gltf::DeformFrames& deformer() {
  const auto* d = dynamic_cast<const gltf::DeformFrames*>(character().instancing->meshes.at(0).frames.get());
  if (!d) throw Error("the character does not deform");
  return *d;
}

void BM_Skin(benchmark::State& state) {
  const gltf::DeformFrames& d = deformer();
  const auto threads = static_cast<unsigned>(state.range(0));
  std::vector<Vec3> p, n;
  int frame = 0;
  for (auto _ : state) {  // NOLINT(clang-analyzer-deadcode.DeadStores): Google Benchmark's loop idiom
    d.evaluate(static_cast<float>(frame++ % 31) / 30, p, n, threads);
    benchmark::DoNotOptimize(p.data());
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(p.size()) * static_cast<std::int64_t>(state.iterations()));
}

void BM_SkinRefit(benchmark::State& state) {
  const gltf::DeformFrames& d = deformer();
  const Scene& mesh = character().instancing->meshes.at(0);
  const auto threads = static_cast<unsigned>(state.range(1));
  auto accel = make_accel(state.range(0) == 0 ? "bvh8" : "embree-low");
  std::vector<Vec3> p, n;
  d.evaluate(0, p, n, threads);
  SceneView view;
  view.indices = mesh.indices;
  view.positions = p;
  BuildConfig config;
  config.threads = threads;
  accel->build(view, config);
  int frame = 1;
  for (auto _ : state) {  // NOLINT(clang-analyzer-deadcode.DeadStores): Google Benchmark's loop idiom
    d.evaluate(static_cast<float>(frame++ % 31) / 30, p, n, threads);
    view.positions = p;
    accel->refit(view);
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(p.size()) * static_cast<std::int64_t>(state.iterations()));
  state.SetLabel(state.range(0) == 0 ? "bvh8" : "embree-low");
}

BENCHMARK(BM_GlbLoad)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_Skin)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_SkinRefit)->Args({0, 1})->Args({1, 1})->Args({0, 2})->Args({1, 2})->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace atracer

BENCHMARK_MAIN();
