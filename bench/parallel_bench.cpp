// Google Benchmark: the cost of one parallel_for of two tiny tasks on two
// threads. "Pool" is util/parallel.h (threads kept for the process, spinning
// a little before they sleep); "FreshThreads" starts and joins the threads every call, as
// parallel_for did before the pool (the baseline, in the same run); "Tbb" is
// oneTBB's parallel_for in a two-thread task_arena (issue 12's comparison).
// Refits and the builders' top levels make many such calls per frame. The
// *Chunks forms run 64 tasks of about a microsecond each, the size of a
// refit's or a build pass's chunks.
#include <benchmark/benchmark.h>

#include <atomic>
#include <thread>
#include <vector>

#include "atracer/util/parallel.h"

#if ATRACER_HAVE_TBB
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>
#endif

namespace atracer {
namespace {

void BM_Pool(benchmark::State& state) {
  std::vector<int> v(2);
  for (auto _ : state) {  // NOLINT(clang-analyzer-deadcode.DeadStores): Google Benchmark's loop idiom
    parallel_for(2, 2, [&](std::size_t k, unsigned) { ++v[k]; });
    benchmark::DoNotOptimize(v.data());
  }
}
BENCHMARK(BM_Pool)->UseRealTime();

void BM_FreshThreads(benchmark::State& state) {
  std::vector<int> v(2);
  for (auto _ : state) {  // NOLINT(clang-analyzer-deadcode.DeadStores): Google Benchmark's loop idiom
    std::atomic<std::size_t> next{0};
    auto work = [&] {
      for (std::size_t k; (k = next.fetch_add(1)) < 2;) ++v[k];
    };
    std::thread helper(work);
    work();
    helper.join();
    benchmark::DoNotOptimize(v.data());
  }
}
BENCHMARK(BM_FreshThreads)->UseRealTime();

/// About a microsecond of arithmetic on chunk k's slot.
void chunk_work(std::vector<float>& out, std::size_t k) {
  float x = static_cast<float>(k);
  for (int i = 0; i < 400; ++i) x = x * 0.999f + 1.0f;
  out[k] = x;
}

void BM_PoolChunks(benchmark::State& state) {
  std::vector<float> v(64);
  for (auto _ : state) {  // NOLINT(clang-analyzer-deadcode.DeadStores): Google Benchmark's loop idiom
    parallel_for(v.size(), 2, [&](std::size_t k, unsigned) { chunk_work(v, k); });
    benchmark::DoNotOptimize(v.data());
  }
}
BENCHMARK(BM_PoolChunks)->UseRealTime();

#if ATRACER_HAVE_TBB
void BM_Tbb(benchmark::State& state) {
  std::vector<int> v(2);
  tbb::task_arena arena(2);
  for (auto _ : state) {  // NOLINT(clang-analyzer-deadcode.DeadStores): Google Benchmark's loop idiom
    arena.execute([&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, 2, 1), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t k = r.begin(); k != r.end(); ++k) ++v[k];
      });
    });
    benchmark::DoNotOptimize(v.data());
  }
}
BENCHMARK(BM_Tbb)->UseRealTime();

void BM_TbbChunks(benchmark::State& state) {
  std::vector<float> v(64);
  tbb::task_arena arena(2);
  for (auto _ : state) {  // NOLINT(clang-analyzer-deadcode.DeadStores): Google Benchmark's loop idiom
    arena.execute([&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, v.size(), 1), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t k = r.begin(); k != r.end(); ++k) chunk_work(v, k);
      });
    });
    benchmark::DoNotOptimize(v.data());
  }
}
BENCHMARK(BM_TbbChunks)->UseRealTime();
#endif

}  // namespace
}  // namespace atracer

BENCHMARK_MAIN();
