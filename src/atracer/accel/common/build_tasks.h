#pragma once
/// \file The binned SAH builder's task scheduler (binned_sah.cpp): a binary
/// tree of build tasks run on a few workers, each split node's children
/// becoming tasks as soon as it is split, with no barrier between levels.
/// Task needs `begin` and `end` (its references); a subtree is built into
/// BuiltSubtree<Node>. The tree of records that results does not depend on
/// the worker count or on which worker ran what.
#include <algorithm>
#include <condition_variable>
#include <deque>
#include <exception>
#include <mutex>
#include <optional>
#include <utility>
#include <vector>

#include "atracer/accel/common/parallel_build.h"
#include "atracer/util/parallel.h"

namespace atracer {

/// The builder's tasks: one record per node it splits or builds as a
/// subtree, kept in a deque (records never move) and linked parent to
/// children. run(threads, work) takes tasks, the one of most references
/// first, on `threads` workers until none is left and none is running;
/// work(rec) splits rec's node (returning its children's tasks, which become
/// records) or builds it whole (into rec.built; returning nothing). A node
/// split on one worker no longer waits for its level's others: the level
/// barriers of parallel_build.h's split_big_tasks left kitchen's first phase
/// (a chain of lopsided splits, 110k -> 109k -> 99k references...) as slow
/// on two threads as on one, while the other thread could build the small
/// sides' subtrees.
template <class Task, class Node>
class BuildTasks {
 public:
  struct Record {
    Task task;
    Record* child[2] = {nullptr, nullptr};
    BuiltSubtree<Node> built;
  };
  explicit BuildTasks(const Task& root) {
    records_.push_back({root, {}, {}});
    queue_.push_back(&records_.front());
  }
  Record& root() { return records_.front(); }

  template <class Work>
  void run(unsigned threads, Work&& work) {
    parallel_for(threads, threads, [&](std::size_t, unsigned) {
      std::unique_lock<std::mutex> lock(mutex_);
      Record* own = nullptr;  // the larger child of this worker's last split
      for (;;) {
        Record* rec = own;
        if (!rec) {
          ready_.wait(lock, [&] { return !queue_.empty() || running_ == 0 || error_; });
          if (queue_.empty() || error_) return;
          auto largest = std::max_element(queue_.begin(), queue_.end(), [](const Record* a, const Record* b) {
            return a->task.end - a->task.begin < b->task.end - b->task.begin;
          });
          rec = *largest;
          queue_.erase(largest);
          ++running_;
        }
        own = nullptr;
        lock.unlock();
        std::optional<std::pair<Task, Task>> split;
        std::exception_ptr error;
        try {
          split = work(*rec);
        } catch (...) {
          error = std::current_exception();
        }
        lock.lock();
        if (split && !error && !error_) {
          try {  // a failed allocation here must not leave the other workers waiting
            records_.push_back({split->first, {}, {}});
            rec->child[0] = &records_.back();
            records_.push_back({split->second, {}, {}});
            rec->child[1] = &records_.back();
            // This worker goes on with the larger child, whose references its
            // split has just written (they are in its cache); the other waits
            // for whichever worker is free.
            const bool left_larger = split->first.end - split->first.begin >= split->second.end - split->second.begin;
            queue_.push_back(rec->child[left_larger ? 1 : 0]);
            own = rec->child[left_larger ? 0 : 1];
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

 private:
  std::deque<Record> records_;
  std::vector<Record*> queue_;
  unsigned running_ = 0;
  std::exception_ptr error_;
  std::mutex mutex_;
  std::condition_variable ready_;
};

}  // namespace atracer
