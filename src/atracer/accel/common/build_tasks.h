#pragma once
/// \file The one scheduler of every top-down builder (binned SAH, BIH, the
/// interval hierarchies' 4-way builder, the kd-tree): a tree of build tasks,
/// each split node's children becoming tasks as soon as it is split, with no
/// barrier between levels, and a layout afterwards that does not depend on
/// the thread count or on which thread ran what (so images stay
/// bit-identical for any -th).
///
/// A task is split as a node while big(task) holds, else built whole, as a
/// subtree of nodes of its own, by one thread. run() has two phases:
///   1. wide: while the largest waiting task is big, has chunked passes of
///      more than one chunk, and holds more than its share (1 / threads) of
///      the waiting references (or fewer tasks than threads wait), it is
///      split on the calling thread with its chunked passes on all threads
///      (parallel_build.h's for_build_chunks), so the top of the tree, where
///      one node holds most of the references, uses every thread;
///   2. tasks: `threads` workers take the waiting task of most references
///      first; after a split a worker goes on with the largest child (whose
///      references its split has just written, in its cache) and leaves the
///      others to whichever worker is free. A node split on one worker never
///      waits for its level's others: the level barriers this replaced left
///      kitchen's chain of lopsided splits (110k -> 109k -> 99k references
///      ...) as slow on two threads as on one.
/// A split must give the same result for any thread count it is passed
/// (chunked reductions merged in chunk order, stable partitions), and touch
/// nothing but its own task's references.
#include <algorithm>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <exception>
#include <mutex>
#include <optional>
#include <type_traits>
#include <utility>
#include <vector>

#include "atracer/accel/common/parallel_build.h"
#include "atracer/util/parallel.h"

namespace atracer {

/// Task: the builder's task (moved, never copied by the scheduler); Split:
/// what a split leaves for the layout (its axis, planes, bounds...); Sub: a
/// subtree built whole (default-constructible; e.g. BuiltSubtree<Node>).
template <class Task, class Split, class Sub>
class BuildTasks {
 public:
  struct Record {
    Task task;
    std::optional<Split> split;  ///< Set when the task was split as a node.
    std::vector<Record*> kids;   ///< Its children's records, in the split's order.
    Sub built{};                 ///< A subtree's nodes, when the task was not split.
    std::uint32_t node = 0;      ///< Its node in the layout (lay_out).
  };

  explicit BuildTasks(Task root) { records_.push_back(Record{std::move(root), {}, {}, {}, 0}); }
  BuildTasks(const BuildTasks&) = delete;
  BuildTasks& operator=(const BuildTasks&) = delete;
  Record& root() { return records_.front(); }

  /// Builds the tree of records on `threads` threads. size(task): its
  /// references (largest first); big(task): split it, else build it whole;
  /// chunked(task): the references its split passes over in kBuildChunk
  /// chunks (0: none, never split wide); split(task, threads, kids) returns
  /// the Split, appends the children's tasks to `kids` (a std::vector<Task>)
  /// and may free what the task no longer needs; build(task, sub) builds the
  /// subtree, or build(task, sub, worker), worker in [0, threads) and never
  /// that of another build running at once (for memory of each worker's
  /// own). Rethrows the first exception of any of them.
  template <class Size, class Big, class Chunked, class SplitFn, class Build>
  void run(unsigned threads, Size&& size, Big&& big, Chunked&& chunked, SplitFn&& split, Build&& build) {
    std::vector<Task> kid_tasks;
    auto split_record = [&](Record& rec, unsigned th, std::vector<Task>& tasks) {
      tasks.clear();
      rec.split.emplace(split(rec.task, th, tasks));
    };
    auto add_kids = [&](Record& rec, std::vector<Task>& tasks) {  // under mutex_ once the workers run
      rec.kids.reserve(tasks.size());
      for (Task& t : tasks) {
        records_.push_back(Record{std::move(t), {}, {}, {}, 0});
        rec.kids.push_back(&records_.back());
      }
    };
    auto largest = [&](const std::vector<Record*>& q) {
      return std::max_element(q.begin(), q.end(), [&](const Record* a, const Record* b) { return size(a->task) < size(b->task); });
    };

    // Phase 1: the wide splits, on this thread, each with its passes on all threads.
    queue_.assign(1, &root());
    while (threads > 1 && !queue_.empty()) {
      const auto top = largest(queue_);
      Record& rec = **top;
      std::size_t total = 0;
      for (const Record* r : queue_) total += size(r->task);
      const std::size_t passes = chunked(rec.task);
      if (!big(rec.task) || passes <= kBuildChunk || (passes * threads <= total && queue_.size() >= threads)) break;
      queue_.erase(top);
      split_record(rec, threads, kid_tasks);
      add_kids(rec, kid_tasks);
      queue_.insert(queue_.end(), rec.kids.begin(), rec.kids.end());
    }

    // Phase 2: the tasks, on `threads` workers.
    parallel_for(threads, threads, [&](std::size_t worker, unsigned) {
      std::vector<Task> tasks;
      std::unique_lock<std::mutex> lock(mutex_);
      Record* own = nullptr;  // the largest child of this worker's last split
      for (;;) {
        Record* rec = own;
        if (!rec) {
          ready_.wait(lock, [&] { return !queue_.empty() || running_ == 0 || error_; });
          if (queue_.empty() || error_) return;
          const auto top = largest(queue_);
          rec = *top;
          queue_.erase(top);
          ++running_;
        }
        own = nullptr;
        lock.unlock();
        std::exception_ptr error;
        bool was_split = false;
        try {
          if (big(rec->task)) {
            split_record(*rec, 1u, tasks);
            was_split = true;
          } else if constexpr (std::is_invocable_v<Build&, const Task&, Sub&, unsigned>) {
            build(rec->task, rec->built, static_cast<unsigned>(worker));
          } else {
            build(rec->task, rec->built);
          }
        } catch (...) {
          error = std::current_exception();
        }
        lock.lock();
        if (was_split && !error && !error_ && !tasks.empty()) {
          try {  // a failed allocation here must not leave the other workers waiting
            add_kids(*rec, tasks);
            const auto next = largest(rec->kids);
            own = *next;
            for (Record* k : rec->kids)
              if (k != own) queue_.push_back(k);
          } catch (...) {
            error = std::current_exception();
          }
        }
        if (error && !error_) error_ = error;
        if (!own) --running_;
        ready_.notify_all();
      }
    });
    if (error_) std::rethrow_exception(error_);
  }

  /// The layout, on this thread: nodes numbered breadth-first, the root 0
  /// and a split record's children the next free numbers, in the order its
  /// split listed them. inner(rec, first) for each split record in that
  /// order (rec.node is its number; first, its first child's, is also how
  /// many nodes are numbered so far), then subtree(rec) for each record
  /// built whole, in the order the breadth-first walk met them.
  template <class Inner, class Subtree>
  void lay_out(Inner&& inner, Subtree&& subtree) {
    std::vector<Record*> level{&root()}, next, subtrees;
    root().node = 0;
    std::uint32_t count = 1;
    while (!level.empty()) {
      next.clear();
      for (Record* rec : level) {
        if (!rec->split) {
          subtrees.push_back(rec);
          continue;
        }
        const std::uint32_t first = count;
        for (Record* k : rec->kids) {
          k->node = count++;
          next.push_back(k);
        }
        inner(*rec, first);
      }
      std::swap(level, next);
    }
    for (Record* rec : subtrees) subtree(*rec);
  }

 private:
  std::deque<Record> records_;  // records never move
  std::vector<Record*> queue_;
  unsigned running_ = 0;
  std::exception_ptr error_;
  std::mutex mutex_;
  std::condition_variable ready_;
};

}  // namespace atracer
