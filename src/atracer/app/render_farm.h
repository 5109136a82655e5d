#pragma once
/// \file The frame loop of `atracer render`, in pieces that one process and the
/// MPI ranks of a cluster (app/mpi_render.h) run alike:
///  - FrameRenderer: one rank's scene, structure and integrator; it updates
///    (builds or refits) and renders whole frames, or blocks of a frame;
///  - frames_to_render: a job's frames, less (with --resume) those whose files
///    in --out are already whole;
///  - ChunkQueue: contiguous chunks of whole -fpb periods, handed out on demand;
///  - RenderCoordinator: rank 0's book-keeping: what to hand out next, stats
///    rows in frame order (the rows of frames skipped by --resume kept), frames
///    assembled from blocks, progress lines, and what is missing at the end.
/// Nothing here knows about MPI: a single process is a job of one rank.
#include <atomic>
#include <cstddef>
#include <iosfwd>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "atracer/anim/updater.h"
#include "atracer/app/options.h"
#include "atracer/app/stats_writer.h"
#include "atracer/util/timer.h"

namespace atracer {

/// frame_NNNNN.png of `frame` (the scene's frame number) in `dir`.
std::string frame_png_path(const std::string& dir, std::size_t frame);
/// Whether frame `frame`'s files in --out (the PNG, and the EXR with --exr)
/// exist and decode at the size of -res: what --resume skips.
bool frame_files_whole(const Options& o, std::size_t frame);
/// For --resume: the rows an existing -statsFile holds (StatsWriter::existing_rows),
/// by frame number; empty without --resume, a stats file, or when it is not a regular file.
std::map<std::size_t, std::string> resume_rows(const Options& o, StatsWriter* stats);
/// The loaded scene's frames (0-based indices into `scene`) that this run
/// renders: all of them, or with --resume those whose files are not whole,
/// and, when the stats file already exists (`rows` given), those without a
/// row in it (a frame finished by a rank that was killed before rank 0 heard
/// of it is whole but has no row: it is rendered again, so no row is lost).
std::vector<std::size_t> frames_to_render(const Options& o, const Scene& scene,
                                          const std::map<std::size_t, std::string>* rows = nullptr);

/// The distributed unit of --distribute tiles: square blocks of 4x4 render tiles.
unsigned block_count(const RenderSettings& s);
PixelRect block_rect(const RenderSettings& s, unsigned block);

/// The RebuildPolicy that -fpb, --rebuild-threshold, --rebuild-rule and --async-rebuild give.
RebuildPolicy rebuild_policy(const Options& o);

/// One rank's renderer: a StructureUpdater (anim/updater.h) that brings the
/// structure to each frame, and the integrator.
class FrameRenderer {
 public:
  /// Makes the structure and the integrator; creates --out when saving.
  FrameRenderer(const Options& o, const Scene& scene);
  /// Loads frame f (0-based in the scene) and builds or refits the structure
  /// (StructureUpdater::update; `fresh`: a chunk's first frame). Returns the
  /// frame's stats so far (frame number, update, memory, nodes).
  FrameStats update(std::size_t f, bool fresh);
  /// What the frame updated last renders with: its structure, view and
  /// camera, and with --shutter the motion blur's (RenderContext::set_motion).
  RenderContext context() const;
  /// StructureUpdater::plan, for a job cut into chunks or resumed: returns
  /// where chunks start (empty: at the -fpb periods).
  std::vector<std::size_t> plan(const std::vector<std::size_t>& todo) { return updater_.plan(todo); }
  using PlannedBuild = StructureUpdater::PlannedBuild;
  std::vector<std::pair<std::size_t, PlannedBuild>> planned_for(std::size_t first, std::size_t last) const {
    return updater_.planned_for(first, last);
  }
  void set_planned(std::size_t f, const PlannedBuild& b) { updater_.set_planned(f, b); }
  std::vector<std::size_t> planned_async_for(std::size_t first, std::size_t last) const {
    return updater_.planned_async_for(first, last);
  }
  void set_planned_async(std::size_t f) { updater_.set_planned_async(f); }
  /// update(), then the whole image; writes the frame's files when saving.
  FrameStats render_frame(std::size_t f, bool fresh);
  /// After update(): renders block `block` of the frame into `linear` (the
  /// block's pixels, row-major) and returns its traversal counters.
  TraversalStats render_block(unsigned block, std::vector<Vec3>& linear) const;
  const Accel& accel() const { return updater_.accel(); }

 private:
  RenderSettings frame_settings() const;
  const Options& o_;
  const Scene& scene_;
  StructureUpdater updater_;
  std::unique_ptr<Integrator> integrator_;
};

/// Writes frame `frame`'s PNG (its linear radiance encoded as render() would)
/// and, with --exr, its EXR into --out, atomically.
void write_frame_files(const Options& o, std::size_t frame, const std::vector<Vec3>& linear);

/// Contiguous chunks of to-do frames. A chunk holds whole -fpb periods (the
/// frames between two scheduled builds), so a chunk's first frame is one that
/// a single process would build too. With `chunk` 0 a chunk is a share of
/// what is left (1/(2 ranks) of the periods, at least one): big chunks first,
/// small ones at the end, so that no rank idles long waiting for a slow one
/// (guided self-scheduling). One rank gets everything in one chunk.
class ChunkQueue {
 public:
  /// `starts`, when not empty, are the frames where periods begin instead of
  /// every rebuild_every-th (FrameRenderer::plan); --chunk then
  /// takes whole periods until it has at least `chunk` frames.
  ChunkQueue(const std::vector<std::size_t>& todo, unsigned rebuild_every, unsigned ranks, unsigned chunk,
             const std::vector<std::size_t>& starts = {});
  /// The next chunk (0-based scene frames, ascending); empty when none is left.
  std::vector<std::size_t> next();

 private:
  std::vector<std::vector<std::size_t>> periods_;
  std::size_t next_ = 0;
  unsigned ranks_, periods_per_chunk_, min_frames_ = 0;
};

/// What a job left undone.
struct FarmReport {
  std::size_t rendered = 0;               ///< Frames finished by this run.
  std::size_t skipped = 0;                ///< Frames --resume found whole.
  std::size_t todo = 0;                   ///< Frames this run set out to render.
  bool stats_ok = true;                   ///< false: the stats file could not be written.
  std::vector<std::size_t> missing;       ///< Frame numbers of the to-do frames not finished.
  std::vector<std::string> failures;      ///< "rank R: message", one per failed rank.
  bool ok() const { return missing.empty() && failures.empty(); }
  /// "frames 3-5, 9 (4 of 29)": the missing frames as ranges.
  std::string missing_text() const;
};

/// Rank 0's side of a job; every method is thread-safe (rank 0 renders on a
/// thread of its own while its main thread serves the other ranks).
class RenderCoordinator {
 public:
  /// `todo`: frames_to_render(); `stats`: the job's stats writer or null.
  /// With `ordered` (every run but an endless loop) stats rows are written in
  /// frame order, each as soon as the rows before it are. `kept`
  /// (resume_rows()): the old file's rows; all are written again, in frame
  /// order, except those of the frames this run renders. A stats file that
  /// cannot be written ends the job: nothing more is handed out.
  /// `starts`: FrameRenderer::plan's frames, or empty (ChunkQueue).
  RenderCoordinator(const Options& o, const Scene& scene, std::vector<std::size_t> todo, unsigned ranks,
                    StatsWriter* stats, std::ostream& log, bool ordered = true,
                    std::map<std::size_t, std::string> kept = {}, const std::vector<std::size_t>& starts = {});
  ~RenderCoordinator();
  RenderCoordinator(const RenderCoordinator&) = delete;
  RenderCoordinator& operator=(const RenderCoordinator&) = delete;

  const std::vector<std::size_t>& todo() const { return todo_; }

  // --distribute frames
  std::vector<std::size_t> next_chunk(unsigned rank);
  /// A rank finished a frame (its files written): the stats row, a progress line.
  void frame_done(unsigned rank, const FrameStats& s);

  // --distribute tiles: to-do frame `index` is todo()[index].
  /// The next block of frame `index`, or -1 when all are handed out (go on to the next frame).
  long next_block(unsigned rank, std::size_t index);
  /// Rank 0's update of frame `index` (the row's update, memory and node columns).
  void frame_updated(std::size_t index, const FrameStats& s);
  /// A block's pixels; the frame whose last block this is gets written.
  void block_done(unsigned rank, std::size_t index, unsigned block, const Vec3* linear, std::size_t pixels,
                  const TraversalStats& s);

  /// A rank failed; what it was rendering stays missing, the others go on.
  void rank_failed(unsigned rank, const std::string& message);
  /// Writes the stats rows still held back (in frame order, past any gaps) and
  /// says what is missing. Later calls of the others change nothing.
  FarmReport finish();
  /// Per rank: frames finished and the seconds spent updating and rendering them.
  std::string balance_text() const;

 private:
  struct Assembly;
  void emit_rows_locked();
  void write_row_locked(const FrameStats& s);
  void write_rows_locked(const std::string& text);
  void progress_locked(unsigned rank, const FrameStats& s);
  void complete_frame_locked(std::size_t index);

  mutable std::mutex m_;
  const Options& o_;
  std::size_t first_frame_, scene_frames_;
  std::vector<std::size_t> todo_;
  ChunkQueue chunks_;
  StatsWriter* stats_;
  std::ostream& log_;
  bool ordered_, finished_ = false, stats_ok_ = true;
  std::map<std::size_t, std::string> rows_;  ///< Frame number -> row not yet written.
  std::size_t next_row_ = 0;                 ///< The frame whose row is written next (scene-local).
  std::vector<bool> done_, in_todo_;         ///< Per scene-local frame.
  std::size_t rendered_ = 0, skipped_ = 0;
  std::vector<std::string> failures_;
  struct RankLoad { std::size_t frames = 0; double ms = 0; };
  std::vector<RankLoad> load_;
  std::map<std::size_t, std::unique_ptr<Assembly>> assembling_;
  Timer clock_;
};

/// This rank's share of a job led by `coord` (one process: all of it): the
/// chunks of frames it is given, or (--distribute tiles) an update of every
/// to-do frame and the blocks it is given, until none is left or `stop` is
/// set (checked between frames; the frame in flight is finished).
void render_share(RenderCoordinator& coord, FrameRenderer& renderer, const Options& o, const std::atomic<bool>* stop);
/// The job's first progress lines: scene, structure, image and threads (then
/// `extra` on the same line), and with --resume how many frames are left.
void log_job_start(std::ostream& log, const Options& o, const Scene& scene, const Accel& accel, std::size_t todo,
                   const std::string& extra = "");

/// `atracer render` in one process: frames_to_render, then FrameRenderer and
/// RenderCoordinator for one rank (--distribute tiles included, so its
/// assembly runs without MPI too). With options.loop it starts over at the
/// end until `stop` is set. Progress goes to `log`. Returns the report
/// (rendered: frames rendered, counting repeats of a loop).
FarmReport run_render_job(const Options& o, std::ostream& log, const std::atomic<bool>* stop = nullptr);

}  // namespace atracer
