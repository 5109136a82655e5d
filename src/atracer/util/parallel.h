#pragma once
/// \file A minimal work-sharing loop: tasks are claimed from an atomic counter
/// by a fixed set of threads. Results must not depend on which thread ran a
/// task; the renderer relies on this for bit-identical images.
#include <algorithm>
#include <atomic>
#include <cstddef>
#include <exception>
#include <functional>
#include <mutex>
#include <string>
#include <system_error>
#include <thread>
#include <vector>

#include "atracer/util/error.h"

namespace atracer {

/// Runs fn(task, worker) for task in [0, n_tasks) on `threads` workers
/// (the caller is worker 0). Rethrows the first exception a task threw;
/// throws Error when the threads cannot be started.
inline void parallel_for(std::size_t n_tasks, unsigned threads,
                         const std::function<void(std::size_t task, unsigned worker)>& fn) {
  if (threads <= 1 || n_tasks <= 1) {
    for (std::size_t i = 0; i < n_tasks; ++i) fn(i, 0);
    return;
  }
  std::atomic<std::size_t> next{0};
  std::exception_ptr error;
  std::mutex error_mutex;
  auto work = [&](unsigned worker) {
    for (;;) {
      const std::size_t i = next.fetch_add(1, std::memory_order_relaxed);
      if (i >= n_tasks) return;
      try {
        fn(i, worker);
      } catch (...) {
        const std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
        next.store(n_tasks, std::memory_order_relaxed);
      }
    }
  };
  std::vector<std::thread> pool;
  pool.reserve(threads - 1);
  try {
    for (unsigned w = 1; w < threads; ++w) pool.emplace_back(work, w);
  } catch (const std::system_error& e) {  // EAGAIN: the thread limit (ulimit -u, cgroup pids.max)
    next.store(n_tasks, std::memory_order_relaxed);
    for (auto& t : pool) t.join();
    throw Error("cannot start " + std::to_string(threads) + " threads (started " + std::to_string(pool.size() + 1) +
                "): " + e.code().message() + "; use fewer (-th)");
  }
  work(0);
  for (auto& t : pool) t.join();
  if (error) std::rethrow_exception(error);
}

/// Runs fn(begin, end) over [0, n) in chunks of `chunk` on `threads` threads
/// (one chunk per task, so the work does not depend on the thread count).
template <class Fn>
inline void parallel_chunks(std::size_t n, unsigned threads, Fn&& fn, std::size_t chunk = 16384) {
  parallel_for((n + chunk - 1) / chunk, n > chunk ? threads : 1, [&](std::size_t c, unsigned) {
    fn(c * chunk, std::min(n, (c + 1) * chunk));
  });
}

}  // namespace atracer
