#pragma once
/// \file A minimal work-sharing loop: tasks are claimed from an atomic counter
/// by a fixed set of threads. Results must not depend on which thread ran a
/// task; the renderer relies on this for bit-identical images.
///
/// The threads are an Executor's: a pool started when first needed and kept,
/// so that a loop costs a wake-up instead of starting threads (which cost
/// more than half of a 1.4 ms refit on two threads). One loop at a time uses
/// an executor; a loop that finds it busy (a loop started from inside
/// another, or from two threads at once) starts threads of its own, as every
/// loop did before the pool. Loops run on the process's executor
/// (Executor::shared()) unless the thread has given itself another with an
/// ExecutorScope: a thread whose loops run beside the process's (the async
/// rebuild's worker, building while the frames render) keeps threads of its
/// own that way.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdint>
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

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#endif

namespace atracer {

/// Threads could not be started (the thread limit: ulimit -u, cgroup pids.max,
/// or the address space for their stacks). The message names no flag or
/// argument: the command line adds its -th, the Python module its `threads`.
class ThreadLimitError : public Error {
 public:
  using Error::Error;
};

namespace detail {

#if defined(__SANITIZE_THREAD__)
inline constexpr bool kUnderTsan = true;
#elif defined(__has_feature)
#if __has_feature(thread_sanitizer)
inline constexpr bool kUnderTsan = true;
#else
inline constexpr bool kUnderTsan = false;
#endif
#else
inline constexpr bool kUnderTsan = false;
#endif

[[noreturn]] inline void throw_thread_limit(unsigned threads, std::size_t started, const std::system_error& e) {
  throw ThreadLimitError("cannot start " + std::to_string(threads) + " threads (started " + std::to_string(started) +
                         "): " + e.code().message() + "; ask for fewer threads");
}

/// Waits a little for `done()` by spinning (about `micros` microseconds)
/// before the caller falls back to blocking; returns done()'s last value.
template <class Done>
inline bool spin_for(Done&& done, int micros) {
  const auto until = std::chrono::steady_clock::now() + std::chrono::microseconds(micros);
  for (;;) {
    for (int i = 0; i < 32; ++i) {
      if (done()) return true;
#if defined(__x86_64__) || defined(__i386__)
      _mm_pause();
#else
      std::this_thread::yield();
#endif
    }
    if (std::chrono::steady_clock::now() >= until) return done();
  }
}

/// The kept threads. Worker i (1-based) may run a loop's work(i) when the
/// loop asks for at least i helpers; the caller is worker 0.
///
/// A loop costs little when loops come close together (a build's levels and
/// chunk passes, a refit's chunks): an idle worker spins for kSpinMicros on
/// the loop generation before it sleeps, and the caller, once the tasks are
/// gone, closes the job instead of waiting for workers that had not joined
/// it yet (they find it closed and skip it). Only workers that joined are
/// waited for, spinning first, then on a condition variable.
class WorkerPool {
 public:
  // Under TSan every atomic load is many times slower and the suite runs two
  // tests at once on two cores: long spins only take the cores from them.
  static constexpr int kSpinMicros = kUnderTsan ? 5 : 50;
  WorkerPool() = default;
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;
  ~WorkerPool() {
    {
      const std::lock_guard<std::mutex> lock(mutex_);
      stop_.store(true, std::memory_order_release);
    }
    wake_.notify_all();
    for (auto& t : threads_) t.join();
  }

  /// Held by the one loop that uses the pool.
  std::mutex& busy() { return busy_; }

  /// With busy() held: offers work(1..helpers) to the pool's threads
  /// (starting any that are missing), runs work(0) on the caller, and returns
  /// when every worker that joined is done. work(i) must return at once when
  /// the loop's tasks are all claimed. Throws Error when threads cannot be
  /// started, after stopping and joining the ones this call started (the
  /// pool keeps only what it had, so a later loop, or a library with threads
  /// of its own such as Embree, is not left without any).
  void run(unsigned helpers, const std::function<void(unsigned)>& work) {
    const std::size_t had = threads_.size();
    while (threads_.size() < helpers) {
      try {
        const auto index = static_cast<unsigned>(threads_.size()) + 1;
        threads_.emplace_back([this, index] { serve(index); });
      } catch (const std::system_error& e) {  // EAGAIN: the thread limit (ulimit -u, cgroup pids.max)
        const std::size_t started = threads_.size();
        shrink_to(had);
        throw_thread_limit(helpers + 1, started + 1, e);
      }
    }
    bool wake = false;
    std::uint64_t gen = 0;
    {
      const std::lock_guard<std::mutex> lock(mutex_);
      job_ = &work;
      helpers_ = helpers;
      gen = generation_.load(std::memory_order_relaxed) + 1;
      joined_.store(gen << kGenShift, std::memory_order_relaxed);  // open, nobody joined
      generation_.store(gen, std::memory_order_release);
      wake = sleepers_ > 0;
    }
    if (wake) wake_.notify_all();
    work(0);
    // Close the job; wait for the workers that joined it.
    const std::uint64_t left = joined_.fetch_or(kClosed, std::memory_order_acq_rel) | kClosed;
    auto all_done = [&] { return (joined_.load(std::memory_order_acquire) & kCountMask) == 0; };
    if ((left & kCountMask) != 0 && !spin_for(all_done, kSpinMicros)) {
      std::unique_lock<std::mutex> lock(mutex_);
      done_.wait(lock, all_done);
    }
  }

 private:
  static constexpr unsigned kGenShift = 32;
  static constexpr std::uint64_t kClosed = 1ull << 31, kCountMask = kClosed - 1, kGenMask = 0xffffffffull;
  /// Stops and joins the workers above `keep` (between loops: with busy() held).
  void shrink_to(std::size_t keep) {
    {
      const std::lock_guard<std::mutex> lock(mutex_);
      keep_.store(keep, std::memory_order_release);
    }
    wake_.notify_all();
    for (std::size_t i = keep; i < threads_.size(); ++i) threads_[i].join();
    threads_.resize(keep);
    const std::lock_guard<std::mutex> lock(mutex_);
    keep_.store(kKeepAll, std::memory_order_release);
  }
  void serve(unsigned index) {
    std::uint64_t seen = 0;
    for (;;) {
      auto leave = [&] { return stop_.load(std::memory_order_acquire) || index > keep_.load(std::memory_order_acquire); };
      auto news = [&] { return leave() || generation_.load(std::memory_order_acquire) != seen; };
      spin_for(news, kSpinMicros);
      std::unique_lock<std::mutex> lock(mutex_);
      if (!news()) {
        ++sleepers_;
        wake_.wait(lock, news);
        --sleepers_;
      }
      if (leave()) return;
      seen = generation_.load(std::memory_order_relaxed);
      if (index > helpers_) continue;  // not asked this time
      const std::function<void(unsigned)>* job = job_;
      lock.unlock();
      // Join the job unless the caller has closed it (or moved on to the next).
      std::uint64_t v = joined_.load(std::memory_order_acquire);
      bool joined = false;
      while ((v >> kGenShift) == (seen & kGenMask) && !(v & kClosed)) {  // joined_ holds the generation's low 32 bits
        if (joined_.compare_exchange_weak(v, v + 1, std::memory_order_acq_rel)) {
          joined = true;
          break;
        }
      }
      if (!joined) continue;
      (*job)(index);
      if (((joined_.fetch_sub(1, std::memory_order_acq_rel) - 1) & kCountMask) == 0) {
        const std::lock_guard<std::mutex> done_lock(mutex_);  // the caller may be between its check and its wait
        done_.notify_one();
      }
    }
  }

  std::mutex busy_;
  std::mutex mutex_;
  std::condition_variable wake_, done_;
  std::vector<std::thread> threads_;
  const std::function<void(unsigned)>* job_ = nullptr;  // with helpers_ and sleepers_: guarded by mutex_
  unsigned helpers_ = 0, sleepers_ = 0;
  std::atomic<std::uint64_t> generation_{0};
  std::atomic<std::uint64_t> joined_{0};  ///< generation << 32 | closed bit | workers in the job
  std::atomic<bool> stop_{false};
  static constexpr std::size_t kKeepAll = ~std::size_t{0};
  std::atomic<std::size_t> keep_{kKeepAll};  ///< Workers with a higher index leave (shrink_to).
};

/// Threads that parallel_for started for one loop because the executor was
/// busy (a count over the process, for tests: a loop that found kept threads
/// adds nothing).
inline std::atomic<std::size_t>& loop_threads_started() {
  static std::atomic<std::size_t> n{0};
  return n;
}

}  // namespace detail

/// Kept worker threads that parallel_for runs its loops on (see the file's
/// comment). Not copyable or movable; its threads stop when it is destroyed,
/// which must not happen during one of its loops.
class Executor {
 public:
  Executor() = default;
  /// The process's executor, which loops use unless an ExecutorScope names another.
  static Executor& shared() {
    static Executor e;
    return e;
  }
  /// The executor loops started on this thread use.
  static Executor& current() {
    Executor* e = scoped();
    return e ? *e : shared();
  }
  detail::WorkerPool& pool() { return pool_; }

 private:
  friend class ExecutorScope;
  static Executor*& scoped() {
    static thread_local Executor* e = nullptr;
    return e;
  }
  detail::WorkerPool pool_;
};

/// Within its lifetime, the loops this thread starts run on `e`.
class ExecutorScope {
 public:
  explicit ExecutorScope(Executor& e) : previous_(Executor::scoped()) { Executor::scoped() = &e; }
  ~ExecutorScope() { Executor::scoped() = previous_; }
  ExecutorScope(const ExecutorScope&) = delete;
  ExecutorScope& operator=(const ExecutorScope&) = delete;

 private:
  Executor* previous_;
};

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
  detail::WorkerPool& pool = Executor::current().pool();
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
      for (unsigned w = 1; w < threads; ++w) {
        own.emplace_back(work, w);
        detail::loop_threads_started().fetch_add(1, std::memory_order_relaxed);
      }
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
/// The threads a loop that is given no count of its own may use on this
/// thread (a FrameSource evaluated on demand, whose positions() takes none:
/// a glTF skin), for this object's lifetime: the updater sets its build
/// threads around loading a frame (-th, --build-threads). 0: unset (every core).
class LoopThreads {
 public:
  explicit LoopThreads(unsigned n) : previous_(slot()) { slot() = n; }
  ~LoopThreads() { slot() = previous_; }
  LoopThreads(const LoopThreads&) = delete;
  LoopThreads& operator=(const LoopThreads&) = delete;
  static unsigned current() { return slot(); }

 private:
  static unsigned& slot() {
    static thread_local unsigned n = 0;
    return n;
  }
  unsigned previous_;
};

/// Runs fn(begin, end) over [0, n) in chunks of `chunk` on `threads` threads
/// (one chunk per task, so the work does not depend on the thread count).
template <class Fn>
inline void parallel_chunks(std::size_t n, unsigned threads, Fn&& fn, std::size_t chunk = 16384) {
  parallel_for((n + chunk - 1) / chunk, n > chunk ? threads : 1, [&](std::size_t c, unsigned) {
    fn(c * chunk, std::min(n, (c + 1) * chunk));
  });
}

}  // namespace atracer
