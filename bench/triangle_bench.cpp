// Google Benchmark: the leaf triangle test, scalar Moeller-Trumbore against
// packs of 4, 8 and 16 (the thesis measured about 3x for 4-wide SSE), and the
// watertight test (--watertight), scalar and in packs of 4 and 8. Each
// iteration tests 16 triangles against one ray from a fixed set.
#include <benchmark/benchmark.h>

#include "atracer/accel/common/packed_triangles.h"
#include "atracer/scene/procedural.h"
#include "atracer/util/rng.h"

namespace atracer {
namespace {

struct Fixture {
  Scene scene = make_random_triangles(16, 3);
  FrameData frame{scene, 0};
  std::vector<Ray> rays;
  Fixture() {
    Rng rng(5);
    for (int i = 0; i < 1024; ++i) {
      const Vec3 o{rng.uniform(-1, 2), rng.uniform(-1, 2), -2.0f};
      const Vec3 target{rng.uniform(0, 1), rng.uniform(0, 1), rng.uniform(0, 1)};
      rays.push_back({o, 0.0f, target - o, kInfinity});
    }
  }
};

/// The scalar test on 16 triangles: Moeller-Trumbore or (Watertight) the watertight test.
template <bool Watertight>
void BM_Scalar16(benchmark::State& state) {
  const Fixture f;
  const SceneView v = f.frame.view();
  std::vector<Triangle> tris;
  for (std::size_t i = 0; i < 16; ++i) tris.push_back(v.triangle(i));
  std::size_t k = 0, hits = 0;
  for (auto _ : state) {  // NOLINT(clang-analyzer-deadcode.DeadStores): Google Benchmark's loop idiom
    const Ray& r = f.rays[k++ & 1023];
    const ShearedRay s = Watertight ? ShearedRay(r) : ShearedRay();
    float best = r.tmax;
    for (const Triangle& t : tris) {
      float th, u, w;
      const bool hit = Watertight ? intersect_triangle_watertight(s, r.tmin, best, t.p0, t.p1, t.p2, th, u, w)
                                  : intersect_triangle(r.org, r.dir, r.tmin, best, t.p0, t.p1, t.p2, th, u, w);
      if (hit) { best = th; ++hits; }
    }
    benchmark::DoNotOptimize(best);
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()) * 16);
  benchmark::DoNotOptimize(hits);
}

/// Packs of W: Lanes = RayLanes (Moeller-Trumbore) or ShearedLanes (watertight).
template <int W, class Lanes = RayLanes<W>>
void BM_Packs16(benchmark::State& state) {
  const Fixture f;
  const SceneView v = f.frame.view();
  PackedTriangles<W> packs;
  packs.clear(Lanes::kWatertight);
  std::vector<std::uint32_t> ids(16);
  for (std::uint32_t i = 0; i < 16; ++i) ids[i] = i;
  BBox b;
  const std::uint32_t first = packs.add_leaf(v, ids.data(), 16, b);
  std::size_t k = 0, hits = 0;
  for (auto _ : state) {  // NOLINT(clang-analyzer-deadcode.DeadStores): Google Benchmark's loop idiom
    Ray r = f.rays[k++ & 1023];
    const Lanes lanes(r);
    Hit h;
    hits += packs.intersect(first, PackedTriangles<W>::packs_for(16), lanes, r, h) ? 1 : 0;
    benchmark::DoNotOptimize(r.tmax);
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()) * 16);
  benchmark::DoNotOptimize(hits);
}

BENCHMARK(BM_Scalar16<false>);
BENCHMARK(BM_Packs16<4>);
BENCHMARK(BM_Packs16<8>);
BENCHMARK(BM_Packs16<16>);
BENCHMARK(BM_Scalar16<true>);
BENCHMARK(BM_Packs16<4, ShearedLanes<4>>);
BENCHMARK(BM_Packs16<8, ShearedLanes<8>>);

}  // namespace
}  // namespace atracer

BENCHMARK_MAIN();
