// Google Benchmark: the cost of one parallel_for of two tiny tasks on two
// threads. "Pool" is util/parallel.h (threads kept for the process and woken
// for each loop); "FreshThreads" starts and joins the threads every call, as
// parallel_for did before the pool (the baseline, in the same run). Refits
// and the builder's top levels make many such calls per frame.
#include <benchmark/benchmark.h>

#include <atomic>
#include <thread>
#include <vector>

#include "atracer/util/parallel.h"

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

}  // namespace
}  // namespace atracer

BENCHMARK_MAIN();
