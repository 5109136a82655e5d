#pragma once
/// \file A minimal work-sharing loop: tasks are claimed from an atomic counter
/// by a fixed set of threads. Results must not depend on which thread ran a
/// task; the renderer relies on this for bit-identical images.
///
/// The threads are a pool started when first needed and kept for the
/// process: a loop costs a wake-up instead of starting threads (which cost
/// more than half of a 1.4 ms refit on two threads). One loop at a time uses
/// the pool; a loop that finds it busy (a loop started from inside another,
/// or from two threads at once) starts threads of its own, as every loop did
/// before the pool.
#include <algorithm>
#include <atomic>
#include <condition_variable>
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

namespace detail {

[[noreturn]] inline void throw_thread_limit(unsigned threads, std::size_t started, const std::system_error& e) {
  throw Error("cannot start " + std::to_string(threads) + " threads (started " + std::to_string(started) +
              "): " + e.code().message() + "; use fewer (-th)");
}

/// The kept threads. Worker i (1-based) runs a loop's work(i) when the loop
/// asks for at least i helpers; the caller is worker 0.
class WorkerPool {
 public:
  static WorkerPool& instance() {
    static WorkerPool pool;
    return pool;
  }
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;
  ~WorkerPool() {
    {
      const std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
    }
    wake_.notify_all();
    for (auto& t : threads_) t.join();
  }

  /// Held by the one loop that uses the pool.
  std::mutex& busy() { return busy_; }

  /// With busy() held: runs work(1..helpers) on the pool's threads (starting
  /// any that are missing) and work(0) on the caller, and returns when all
  /// are done. Throws Error when threads cannot be started.
  void run(unsigned helpers, const std::function<void(unsigned)>& work) {
    while (threads_.size() < helpers) {
      try {
        const auto index = static_cast<unsigned>(threads_.size()) + 1;
        threads_.emplace_back([this, index] { serve(index); });
      } catch (const std::system_error& e) {  // EAGAIN: the thread limit (ulimit -u, cgroup pids.max)
        throw_thread_limit(helpers + 1, threads_.size() + 1, e);
      }
    }
    {
      const std::lock_guard<std::mutex> lock(mutex_);
      job_ = &work;
      helpers_ = helpers;
      running_ = helpers;
      ++generation_;
    }
    wake_.notify_all();
    work(0);
    std::unique_lock<std::mutex> lock(mutex_);
    done_.wait(lock, [this] { return running_ == 0; });
    job_ = nullptr;
  }

 private:
  WorkerPool() = default;
  void serve(unsigned index) {
    std::uint64_t seen = 0;
    std::unique_lock<std::mutex> lock(mutex_);
    for (;;) {
      wake_.wait(lock, [&] { return stop_ || (generation_ != seen && index <= helpers_ && job_); });
      if (stop_) return;
      seen = generation_;
      const std::function<void(unsigned)>* job = job_;
      lock.unlock();
      (*job)(index);
      lock.lock();
      if (--running_ == 0) done_.notify_one();
    }
  }

  std::mutex busy_;
  std::mutex mutex_;
  std::condition_variable wake_, done_;
  std::vector<std::thread> threads_;
  const std::function<void(unsigned)>* job_ = nullptr;
  unsigned helpers_ = 0, running_ = 0;
  std::uint64_t generation_ = 0;
  bool stop_ = false;
};

}  // namespace detail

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
  const std::function<void(unsigned)> work = [&](unsigned worker) {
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
  // A loop started from a task of a pool loop on this same thread must not
  // try the pool's lock this thread holds (undefined for std::mutex).
  static thread_local bool in_pool_loop = false;
  detail::WorkerPool& pool = detail::WorkerPool::instance();
  std::unique_lock<std::mutex> busy(pool.busy(), std::defer_lock);
  if (!in_pool_loop && busy.try_lock()) {
    struct Flag {
      bool& f;
      explicit Flag(bool& b) : f(b) { f = true; }
      ~Flag() { f = false; }
      Flag(const Flag&) = delete;
      Flag& operator=(const Flag&) = delete;
    } flag(in_pool_loop);
    pool.run(threads - 1, work);
  } else {
    std::vector<std::thread> own;
    own.reserve(threads - 1);
    try {
      for (unsigned w = 1; w < threads; ++w) own.emplace_back(work, w);
    } catch (const std::system_error& e) {
      next.store(n_tasks, std::memory_order_relaxed);
      for (auto& t : own) t.join();
      detail::throw_thread_limit(threads, own.size() + 1, e);
    }
    work(0);
    for (auto& t : own) t.join();
  }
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
