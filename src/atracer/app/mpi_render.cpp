// `atracer render` on MPI (see mpi_render.h). The protocol, all point-to-point
// on MPI_COMM_WORLD, every message MPI_BYTE:
//   rank r -> 0  kRequest  frames: nothing; tiles: the to-do index r has updated
//   0 -> rank r  kAssign   frames: the chunk (uint64: its frame count n, its n frames,
//                          then the count m of planned builds it needs and m
//                          triples frame, reason, build frame (FrameRenderer::
//                          planned_for), then the count k of planned async
//                          starts and those k frames; empty: no more work);
//                          tiles: the block (int64, -1: go on to the next frame)
//   rank r -> 0  kFrame    frames: a finished frame's FrameStats (its files are written)
//   rank r -> 0  kBlock    tiles: BlockHeader, then the block's linear pixels (Vec3)
//   rank r -> 0  kFailed   the error that stopped rank r (it asks for nothing more)
// Ranks are assumed to be alike (one binary, one architecture): structs go as bytes.
#include <mpi.h>

#include <chrono>
#include <cstring>
#include <ostream>
#include <set>
#include <thread>
#include <type_traits>

#include "atracer/app/mpi_render.h"
#include "atracer/app/render_farm.h"
#include "atracer/app/render_job.h"
#include "atracer/util/file_io.h"
#include "atracer/util/parse.h"

namespace atracer {

bool mpi_available() { return true; }

namespace {

enum Tag : int { kRequest = 1, kAssign, kFrame, kBlock, kFailed };

struct BlockHeader {
  std::uint64_t index;
  std::uint32_t block;
  TraversalStats stats;
};
static_assert(std::is_trivially_copyable_v<FrameStats> && std::is_trivially_copyable_v<BlockHeader>);

/// Thrown on the ranks that see a stop request (Ctrl-C, SIGTERM from mpirun) while they wait.
struct Stopped {};

/// Sleeps between polls: 50 us at first, doubling to 2 ms while nothing comes. Open MPI's blocking
/// calls spin a core; this costs a rank's main thread well under 1% of one, and a request waits
/// at most 2 ms (a frame takes longer).
class Backoff {
 public:
  void sleep() {
    std::this_thread::sleep_for(std::chrono::microseconds(us_));
    us_ = std::min(us_ * 2, 2000);
  }
  void reset() { us_ = 50; }

 private:
  int us_ = 50;
};

class Comm {
 public:
  explicit Comm(const std::atomic<bool>* stop) : stop_(stop) {
    int provided = 0;
    MPI_Init_thread(nullptr, nullptr, MPI_THREAD_FUNNELED, &provided);
    MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
    MPI_Comm_size(MPI_COMM_WORLD, &size_);
    if (provided < MPI_THREAD_FUNNELED) throw Error("the MPI library does not support MPI_THREAD_FUNNELED");
  }
  /// MPI_Finalize after a barrier that does not spin (an early rank must not take a busy one's core).
  void finalize() {
    MPI_Request r;
    MPI_Ibarrier(MPI_COMM_WORLD, &r);
    wait(r);
    MPI_Finalize();
  }
  int rank() const { return rank_; }
  unsigned size() const { return static_cast<unsigned>(size_); }
  bool stopped() const { return stop_ && stop_->load(); }

  /// Polls r until it completes; throws Stopped when a stop is requested first.
  void wait(MPI_Request& r) const {
    Backoff backoff;
    for (int flag = 0;;) {
      MPI_Test(&r, &flag, MPI_STATUS_IGNORE);
      if (flag) return;
      if (stopped()) throw Stopped{};
      backoff.sleep();
    }
  }
  void send(int dest, int tag, const void* data, std::size_t bytes) const {
    MPI_Request r;
    MPI_Isend(data, static_cast<int>(bytes), MPI_BYTE, dest, tag, MPI_COMM_WORLD, &r);
    wait(r);
  }
  template <class T>
  void send_vector(int dest, int tag, const std::vector<T>& v) const {
    send(dest, tag, v.data(), v.size() * sizeof(T));
  }
  /// A pending message from anyone, if there is one: its source, tag and bytes.
  bool probe(int& source, int& tag, std::vector<char>& bytes) const {
    int flag = 0;
    MPI_Status st;
    MPI_Iprobe(MPI_ANY_SOURCE, MPI_ANY_TAG, MPI_COMM_WORLD, &flag, &st);
    if (!flag) return false;
    source = st.MPI_SOURCE;
    tag = st.MPI_TAG;
    receive(st, bytes);
    return true;
  }
  /// Waits for the next message from `source` with `tag`.
  std::vector<char> receive_from(int source, int tag) const {
    Backoff backoff;
    for (int flag = 0;;) {
      MPI_Status st;
      MPI_Iprobe(source, tag, MPI_COMM_WORLD, &flag, &st);
      if (flag) {
        std::vector<char> bytes;
        receive(st, bytes);
        return bytes;
      }
      if (stopped()) throw Stopped{};
      backoff.sleep();
    }
  }

 private:
  static void receive(const MPI_Status& st, std::vector<char>& bytes) {
    int count = 0;
    MPI_Get_count(&st, MPI_BYTE, &count);
    bytes.resize(static_cast<std::size_t>(count));
    MPI_Recv(bytes.data(), count, MPI_BYTE, st.MPI_SOURCE, st.MPI_TAG, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
  }
  const std::atomic<bool>* stop_;
  int rank_ = 0, size_ = 1;
};

template <class T>
std::vector<T> as_vector(const std::vector<char>& bytes) {
  std::vector<T> v(bytes.size() / sizeof(T));
  if (!v.empty()) std::memcpy(v.data(), bytes.data(), v.size() * sizeof(T));
  return v;
}

template <class T>
T as_value(const std::vector<char>& bytes) {
  T v{};
  if (bytes.size() < sizeof(T)) throw Error("a malformed message from another rank");
  std::memcpy(&v, bytes.data(), sizeof(T));
  return v;
}

/// Every rank's outcome of setting up (loading the scene ...), gathered on rank 0 without spinning.
struct SetupStatus {
  int code = 0;  ///< 0 ok, 1 error, 2 usage error, 130 interrupted
  double load_ms = 0;
  int message_bytes = 0;
};

std::vector<SetupStatus> gather_status(const Comm& comm, const SetupStatus& mine, const std::string& message,
                                       std::vector<std::string>& messages) {
  std::vector<SetupStatus> all(comm.rank() == 0 ? comm.size() : 0);
  MPI_Request r;
  MPI_Igather(&mine, sizeof mine, MPI_BYTE, all.data(), sizeof mine, MPI_BYTE, 0, MPI_COMM_WORLD, &r);
  comm.wait(r);
  std::vector<int> counts, offsets;
  std::string text;
  if (comm.rank() == 0) {
    int at = 0;
    for (const auto& s : all) {
      counts.push_back(s.message_bytes);
      offsets.push_back(at);
      at += s.message_bytes;
    }
    text.resize(static_cast<std::size_t>(at));
  }
  MPI_Igatherv(message.data(), static_cast<int>(message.size()), MPI_BYTE, text.data(), counts.data(), offsets.data(),
               MPI_BYTE, 0, MPI_COMM_WORLD, &r);
  comm.wait(r);
  for (std::size_t i = 0; i < all.size(); ++i) messages.push_back(text.substr(static_cast<std::size_t>(offsets[i]), static_cast<std::size_t>(counts[i])));
  return all;
}

template <class T>
void broadcast_vector(const Comm& comm, std::vector<T>& v) {
  std::uint64_t n = v.size();
  MPI_Request r;
  MPI_Ibcast(&n, sizeof n, MPI_BYTE, 0, MPI_COMM_WORLD, &r);
  comm.wait(r);
  v.resize(n);
  MPI_Ibcast(v.data(), static_cast<int>(n * sizeof(T)), MPI_BYTE, 0, MPI_COMM_WORLD, &r);
  comm.wait(r);
}

/// Tells rank 0 what stopped this rank (it then asks for nothing more).
void send_failure(const Comm& comm, const std::exception& e) {
  const std::string m = e.what();
  comm.send(0, kFailed, m.data(), m.size());
}

/// Rank > 0, --distribute frames: ask for chunks until there are none; false if this rank failed.
bool work_on_frames(const Comm& comm, FrameRenderer& renderer) {
  for (;;) {
    comm.send(0, kRequest, nullptr, 0);
    const auto message = as_vector<std::uint64_t>(comm.receive_from(0, kAssign));
    if (message.empty()) return true;
    const auto n = static_cast<std::size_t>(message.at(0));
    const std::vector<std::uint64_t> chunk(message.begin() + 1, message.begin() + 1 + static_cast<std::ptrdiff_t>(n));
    const auto m = static_cast<std::size_t>(message.at(n + 1));
    for (std::size_t k = 0; k < m; ++k) {
      const std::size_t at = n + 2 + 3 * k;
      renderer.set_planned(message.at(at), {static_cast<RebuildReason>(message.at(at + 1)), message.at(at + 2)});
    }
    const std::size_t async_at = n + 2 + 3 * m;
    for (std::size_t k = 0; k < message.at(async_at); ++k) renderer.set_planned_async(message.at(async_at + 1 + k));
    for (std::size_t i = 0; i < chunk.size(); ++i) {
      if (comm.stopped()) throw Stopped{};
      FrameStats s;
      try {
        s = renderer.render_frame(chunk[i], i == 0);
      } catch (const Interrupted&) {
        throw Stopped{};
      } catch (const std::exception& e) {
        send_failure(comm, e);
        return false;
      }
      comm.send(0, kFrame, &s, sizeof s);
    }
  }
}

/// Rank > 0, --distribute tiles: update every to-do frame, render the blocks rank 0 gives.
bool work_on_tiles(const Comm& comm, FrameRenderer& renderer, const std::vector<std::uint64_t>& todo) {
  std::vector<Vec3> pixels;
  std::vector<char> message;
  for (std::uint64_t index = 0; index < todo.size(); ++index) {
    try {
      (void)renderer.update(todo[index], index == 0);
      for (;;) {
        comm.send(0, kRequest, &index, sizeof index);
        const auto block = as_value<std::int64_t>(comm.receive_from(0, kAssign));
        if (block < 0) break;
        if (comm.stopped()) throw Stopped{};
        const BlockHeader h{index, static_cast<std::uint32_t>(block), renderer.render_block(static_cast<unsigned>(block), pixels)};
        message.resize(sizeof h + pixels.size() * sizeof(Vec3));
        std::memcpy(message.data(), &h, sizeof h);
        std::memcpy(message.data() + sizeof h, pixels.data(), pixels.size() * sizeof(Vec3));
        comm.send(0, kBlock, message.data(), message.size());
      }
    } catch (const Interrupted&) {
      throw Stopped{};
    } catch (const std::exception& e) {
      send_failure(comm, e);
      return false;
    }
  }
  return true;
}

void print_report(const FarmReport& r, std::ostream& log, bool interrupted) {
  for (const auto& f : r.failures) log << "atracer: error: " << printable(f) << "\n";
  if (!r.missing.empty())
    log << "atracer: " << (interrupted ? "interrupted; " : "") << r.missing.size() << " of the " << r.todo
        << " frame(s) to render missing: " << r.missing_text() << " (every finished frame is whole"
        << (r.stats_ok ? " and has its stats row" : "") << "; rerun with --resume to render only the rest)\n";
}

}  // namespace

int run_render_mpi(const Options& o, std::ostream& log, const std::atomic<bool>* stop) {
  if (o.loop) throw UsageError("-f and --headless-loop loop forever: they do not go with an MPI job");
  Comm comm(stop);
  const bool root = comm.rank() == 0;
  try {
    // 1. Every rank sets up on its own; rank 0 hears how each did, and reports a failure once.
    SetupStatus mine;
    std::string message;
    std::optional<Scene> scene;
    std::optional<FrameRenderer> renderer;
    std::optional<StatsWriter> stats;
    std::unique_ptr<RenderCoordinator> coord;
    std::vector<std::uint64_t> todo;
    try {
      check_outputs_are_not_inputs(o);
      o.build.validate();
      o.render.validate();
      const Timer t;
      scene.emplace(load_scene_for(o));
      mine.load_ms = t.ms();
      renderer.emplace(o, *scene);
      std::vector<std::size_t> starts;
      if (root) {
        if (!o.stats_file.empty())
          stats.emplace(o.stats_file, renderer->accel().name(), scene->name, o.render.threads, o.render.width, o.render.height);
        std::map<std::size_t, std::string> kept = resume_rows(o, stats ? &*stats : nullptr);
        if (stats)
          for (const auto& w : stats->resume_warnings()) log << "warning: " << printable(w) << "\n";
        for (const std::size_t f : frames_to_render(o, *scene, &kept)) todo.push_back(f);
        const std::vector<std::size_t> frames(todo.begin(), todo.end());
        // -fpb auto: builds on the frames one process builds on, whichever rank renders them.
        if (!o.distribute_tiles && comm.size() > 1) starts = renderer->plan(frames);
        coord = std::make_unique<RenderCoordinator>(o, *scene, frames, comm.size(), stats ? &*stats : nullptr, log, true,
                                                    std::move(kept), starts);
      }
    } catch (const Interrupted& e) {
      mine.code = 130;
      message = e.what();
    } catch (const UsageError& e) {
      mine.code = 2;
      message = e.what();
    } catch (const std::bad_alloc&) {
      mine.code = 1;
      message = "out of memory: the scene, its structure or the image need more than this machine allows";
    } catch (const std::exception& e) {
      mine.code = 1;
      message = e.what();
    }
    mine.message_bytes = static_cast<int>(message.size());
    std::vector<std::string> messages;
    const std::vector<SetupStatus> all = gather_status(comm, mine, message, messages);
    int verdict = 0;
    if (root) {
      std::set<std::string> said;
      for (unsigned r = 0; r < comm.size(); ++r) {
        if (all[r].code == 0) continue;
        if (!verdict || all[r].code == 2) verdict = all[r].code;
        if (!said.insert(messages[r]).second) continue;  // the same error on many ranks: said once
        const std::string who = r == 0 ? "" : "rank " + std::to_string(r) + ": ";
        log << "atracer: " << (all[r].code == 1 ? "error: " : "") << printable(who + messages[r]) << "\n";
      }
    }
    MPI_Request req;
    MPI_Ibcast(&verdict, 1, MPI_INT, 0, MPI_COMM_WORLD, &req);
    comm.wait(req);
    if (verdict != 0) {
      comm.finalize();
      return verdict;
    }
    if (o.distribute_tiles) broadcast_vector(comm, todo);
    if (root && !o.quiet) {
      for (const auto& w : scene->warnings) log << "warning: " << printable(w) << "\n";
      double lo = all[0].load_ms;
      double hi = lo;
      for (const auto& s : all) lo = std::min(lo, s.load_ms), hi = std::max(hi, s.load_ms);
      char line[160];
      std::snprintf(line, sizeof line, "; %u MPI rank(s), --distribute %s; scene load %.2f-%.2f s per rank", comm.size(),
                    o.distribute_tiles ? "tiles" : "frames", lo / 1000.0, hi / 1000.0);
      log_job_start(log, o, *scene, renderer->accel(), todo.size(), line);
    }

    // 2. The job.
    if (!root) {
      const bool ok = o.distribute_tiles ? work_on_tiles(comm, *renderer, todo) : work_on_frames(comm, *renderer);
      comm.finalize();
      return ok ? 0 : 1;
    }
    const Timer clock;
    std::atomic<bool> local_done{false};
    auto stopped = [&] { return stop && stop->load(); };
    std::thread local([&] {
      try {
        // Once the main thread has finished the coordinator (a stop), it hands out nothing more.
        render_share(*coord, *renderer, o, stop);
      } catch (const Interrupted&) {
      } catch (const std::exception& e) {
        coord->rank_failed(0, e.what());
      }
      local_done.store(true);
    });
    std::vector<bool> finished(comm.size(), false);
    finished[0] = true;
    // Nothing to do (all resumed): in tiles mode the other ranks ask for nothing; in frames
    // mode they still ask once and are told there is no chunk.
    if (todo.empty() && o.distribute_tiles) finished.assign(comm.size(), true);
    bool interrupted = false;
    try {
      int source = 0, tag = 0;
      std::vector<char> bytes;
      Backoff backoff;
      for (;;) {
        bool all_finished = local_done.load();
        for (unsigned r = 1; r < comm.size(); ++r) all_finished = all_finished && finished[r];
        if (all_finished) break;
        if (stopped()) {
          interrupted = true;
          break;
        }
        if (!comm.probe(source, tag, bytes)) {
          backoff.sleep();
          continue;
        }
        backoff.reset();
        const auto r = static_cast<unsigned>(source);
        try {
        if (tag == kRequest && !o.distribute_tiles) {
          const std::vector<std::size_t> frames = coord->next_chunk(r);
          std::vector<std::uint64_t> chunk;
          if (frames.empty()) {
            finished[r] = true;
          } else {
            chunk.push_back(frames.size());
            chunk.insert(chunk.end(), frames.begin(), frames.end());
            // The plan is only read once rendering runs.
            const auto planned = renderer->planned_for(frames.front(), frames.back());
            chunk.push_back(planned.size());
            for (const auto& [f, b] : planned) {
              chunk.push_back(f);
              chunk.push_back(static_cast<std::uint64_t>(b.reason));
              chunk.push_back(b.build_frame);
            }
            const auto async = renderer->planned_async_for(frames.front(), frames.back());
            chunk.push_back(async.size());
            chunk.insert(chunk.end(), async.begin(), async.end());
          }
          comm.send_vector(source, kAssign, chunk);
        } else if (tag == kRequest) {
          const auto index = as_value<std::uint64_t>(bytes);
          const std::int64_t block = coord->next_block(r, index);
          if (block < 0 && index + 1 >= todo.size()) finished[r] = true;
          comm.send(source, kAssign, &block, sizeof block);
        } else if (tag == kFrame) {
          coord->frame_done(r, as_value<FrameStats>(bytes));
        } else if (tag == kBlock) {
          const auto h = as_value<BlockHeader>(bytes);
          const std::size_t pixels = (bytes.size() - sizeof h) / sizeof(Vec3);
          std::vector<Vec3> linear(pixels);
          std::memcpy(linear.data(), bytes.data() + sizeof h, pixels * sizeof(Vec3));
          coord->block_done(r, h.index, h.block, linear.data(), pixels, h.stats);
        } else if (tag == kFailed) {
          coord->rank_failed(r, std::string(bytes.begin(), bytes.end()));
          finished[r] = true;
        }
        } catch (const Stopped&) {
          throw;
        } catch (const std::exception& ex) {  // rank 0's own outputs (the stats file): it hands out nothing more
          coord->rank_failed(0, ex.what());
          if (tag == kRequest) {  // the rank that asked still waits for an answer: none
            const std::int64_t none = -1;
            if (o.distribute_tiles) comm.send(source, kAssign, &none, sizeof none);
            else comm.send(source, kAssign, nullptr, 0);
            finished[r] = true;
          }
        }
      }
    } catch (const Stopped&) {
      interrupted = true;
    }
    // Report before anything that can wait: a killed rank makes mpirun stop the others within a second.
    const FarmReport report = coord->finish();
    print_report(report, log, interrupted);
    if (!o.quiet && !interrupted) {
      const double s = clock.ms() / 1000.0;
      char line[128];
      std::snprintf(line, sizeof line, "rendered %zu frame(s) in %.2f s (%.2f frames/s) on %u rank(s)", report.rendered, s,
                    s > 0 ? static_cast<double>(report.rendered) / s : 0.0, comm.size());
      log << line;
      if (!o.distribute_tiles) log << "; " << coord->balance_text();
      log << "\n";
    }
    log << std::flush;
    local.join();
    if (interrupted) return 130;
    comm.finalize();
    return report.ok() ? 0 : 1;
  } catch (const Stopped&) {
    return 130;
  }
}

}  // namespace atracer
