// rank 0's side of `atracer render` (render_farm.h): the chunks of frames
// handed out (ChunkQueue), and the RenderCoordinator's book-keeping: stats
// rows in frame order, frames assembled from blocks, progress lines, and what
// is missing at the end.
#include <algorithm>
#include <cstdio>
#include <ostream>
#include <set>
#include <utility>

#include "atracer/app/render_farm.h"
#include "atracer/app/render_job.h"
#include "atracer/util/file_io.h"
#include "atracer/util/parse.h"

namespace atracer {

// ---------------------------------------------------------------- ChunkQueue

ChunkQueue::ChunkQueue(const std::vector<std::size_t>& todo, unsigned rebuild_every, unsigned ranks, unsigned chunk,
                       const std::vector<std::size_t>& starts)
    : ranks_(std::max(1u, ranks)) {
  const std::size_t period = std::max(1u, rebuild_every);
  const std::set<std::size_t> begins(starts.begin(), starts.end());
  for (const std::size_t f : todo) {
    const bool begin = starts.empty() ? periods_.empty() || periods_.back().back() / period != f / period
                                      : periods_.empty() || begins.count(f) != 0;
    if (begin) periods_.emplace_back();
    periods_.back().push_back(f);
  }
  if (starts.empty()) {
    periods_per_chunk_ = chunk == 0 ? 0 : static_cast<unsigned>((chunk + period - 1) / period);
  } else {
    periods_per_chunk_ = 0;
    min_frames_ = chunk;  // periods of any length: whole ones until the chunk has `chunk` frames
  }
}

std::vector<std::size_t> ChunkQueue::next() {
  const std::size_t left = periods_.size() - next_;
  std::vector<std::size_t> chunk;
  if (min_frames_ > 0) {
    while (next_ < periods_.size() && chunk.size() < min_frames_) {
      chunk.insert(chunk.end(), periods_[next_].begin(), periods_[next_].end());
      ++next_;
    }
    return chunk;
  }
  std::size_t take = left;
  if (ranks_ > 1 || periods_per_chunk_ > 0)
    take = periods_per_chunk_ > 0 ? periods_per_chunk_ : std::max<std::size_t>(1, left / (2 * ranks_));
  take = std::min(take, left);
  for (std::size_t i = 0; i < take; ++i, ++next_) chunk.insert(chunk.end(), periods_[next_].begin(), periods_[next_].end());
  return chunk;
}

// ---------------------------------------------------------------- FarmReport

std::string FarmReport::missing_text() const {
  std::string out;
  for (std::size_t i = 0; i < missing.size();) {
    std::size_t j = i;
    while (j + 1 < missing.size() && missing[j + 1] == missing[j] + 1) ++j;
    if (!out.empty()) out += ", ";
    out += std::to_string(missing[i]);
    if (j > i) out += "-" + std::to_string(missing[j]);
    i = j + 1;
  }
  return out;
}

// ---------------------------------------------------------------- RenderCoordinator

struct RenderCoordinator::Assembly {
  std::vector<Vec3> linear;
  unsigned handed = 0, returned = 0;
  bool updated = false;
  FrameStats stats;
  Timer started;
};

RenderCoordinator::RenderCoordinator(const Options& o, const Scene& scene, std::vector<std::size_t> todo,
                                     unsigned ranks, StatsWriter* stats, std::ostream& log, bool ordered,
                                     std::map<std::size_t, std::string> kept, const std::vector<std::size_t>& starts)
    : o_(o), first_frame_(o.frames ? o.frames->first : 0), scene_frames_(scene.rendered_frame_count()), todo_(std::move(todo)),
      chunks_(todo_, o.rebuild_every, ranks, o.chunk, starts), stats_(stats), log_(log), ordered_(ordered),
      done_(scene_frames_, false), in_todo_(scene_frames_, false), load_(std::max(1u, ranks)) {
  skipped_ = scene_frames_ - todo_.size();
  for (const std::size_t f : todo_) in_todo_[f] = true;
  if (stats_ && ordered_)
    for (auto it = kept.begin(); it != kept.end(); ++it) {  // rows of frames outside --frames are kept too
      const std::size_t frame = it->first;
      if (frame < first_frame_ || frame - first_frame_ >= scene_frames_ || !in_todo_[frame - first_frame_])
        rows_[frame] = std::move(it->second);
    }
  const std::lock_guard<std::mutex> lock(m_);
  emit_rows_locked();
}

RenderCoordinator::~RenderCoordinator() = default;

void RenderCoordinator::emit_rows_locked() {
  if (!stats_ || !ordered_ || !stats_ok_) return;
  std::string text;
  // Rows go out in frame order: each as soon as every frame before it has its
  // row, or is missing for good. Kept rows of frames before --frames come first.
  while (!rows_.empty() && rows_.begin()->first < first_frame_) {
    text += rows_.begin()->second;
    rows_.erase(rows_.begin());
  }
  while (next_row_ < scene_frames_) {
    const auto it = rows_.find(first_frame_ + next_row_);
    if (it != rows_.end()) {
      text += it->second;
      rows_.erase(it);
    } else if (in_todo_[next_row_] && !finished_) {
      break;  // its frame is still to come
    }
    ++next_row_;
  }
  if (finished_)  // and kept rows after --frames last
    for (auto it = rows_.begin(); it != rows_.end(); it = rows_.erase(it)) text += it->second;
  if (!text.empty()) write_rows_locked(text);
}

void RenderCoordinator::write_rows_locked(const std::string& text) {
  try {
    stats_->write_rows(text);
  } catch (...) {
    // The job cannot go on without its stats: nothing more is handed out.
    stats_ok_ = false;
    finished_ = true;
    throw;
  }
}

void RenderCoordinator::write_row_locked(const FrameStats& s) {
  if (!stats_ || !stats_ok_) return;
  if (ordered_) {
    rows_[s.frame] = stats_->format(s);
    emit_rows_locked();
  } else {
    write_rows_locked(stats_->format(s));
  }
}

std::vector<std::size_t> RenderCoordinator::next_chunk(unsigned) {
  const std::lock_guard<std::mutex> lock(m_);
  if (finished_) return {};
  return chunks_.next();
}

void RenderCoordinator::progress_locked(unsigned rank, const FrameStats& s) {
  load_.at(rank).frames += 1;
  load_.at(rank).ms += s.update_ms + s.render_ms;
  ++rendered_;
  if (o_.quiet) return;
  const double per_frame = clock_.ms() / static_cast<double>(rendered_);
  const double left = o_.loop ? 0 : per_frame * static_cast<double>(todo_.size() - std::min(rendered_, todo_.size())) / 1000.0;
  char line[320];
  std::snprintf(line, sizeof line, "frame %zu/%zu (#%zu): %s %.2f ms, render %.2f ms, %.2f Mrays/s%s%s",
                o_.loop ? (s.frame - first_frame_ + 1) : rendered_, o_.loop ? scene_frames_ : todo_.size(), s.frame,
                s.rebuilt ? "build" : "refit", s.update_ms, s.render_ms,
                static_cast<double>(s.rays) / (s.render_ms * 1000.0),
                o_.loop ? "" : (", ~" + std::to_string(std::lround(left)) + " s left").c_str(),
                load_.size() > 1 && !o_.distribute_tiles ? (" [rank " + std::to_string(rank) + "]").c_str() : "");
  log_ << line << "\n" << std::flush;
}

void RenderCoordinator::frame_done(unsigned rank, const FrameStats& s) {
  const std::lock_guard<std::mutex> lock(m_);
  if (finished_ || s.frame < first_frame_ || s.frame - first_frame_ >= scene_frames_) return;
  done_[s.frame - first_frame_] = true;
  progress_locked(rank, s);
  write_row_locked(s);
}

long RenderCoordinator::next_block(unsigned, std::size_t index) {
  const std::lock_guard<std::mutex> lock(m_);
  if (finished_ || index >= todo_.size()) return -1;
  auto& a = assembling_[index];
  if (!a) {
    a = std::make_unique<Assembly>();
    if (done_[todo_[index]]) a->handed = block_count(o_.render);  // already assembled once
  }
  if (a->handed >= block_count(o_.render)) return -1;
  return a->handed++;
}

void RenderCoordinator::frame_updated(std::size_t index, const FrameStats& s) {
  const std::lock_guard<std::mutex> lock(m_);
  if (finished_ || index >= todo_.size()) return;
  auto& a = assembling_[index];
  if (!a) a = std::make_unique<Assembly>();
  const TraversalStats counted{a->stats.rays, a->stats.nodes_visited, a->stats.tris_tested};
  a->stats = s;
  a->stats.rays = counted.rays;
  a->stats.nodes_visited = counted.nodes_visited;
  a->stats.tris_tested = counted.tris_tested;
  a->updated = true;
  complete_frame_locked(index);
}

void RenderCoordinator::block_done(unsigned, std::size_t index, unsigned block, const Vec3* linear,
                                   std::size_t pixels, const TraversalStats& s) {
  const std::lock_guard<std::mutex> lock(m_);
  if (finished_ || index >= todo_.size()) return;
  auto& a = assembling_[index];
  if (!a) a = std::make_unique<Assembly>();
  const RenderSettings& rs = o_.render;
  const PixelRect r = block_rect(rs, block);
  if (block >= block_count(rs) || pixels != static_cast<std::size_t>(r.x1 - r.x0) * (r.y1 - r.y0))
    throw Error("a block of frame " + std::to_string(first_frame_ + todo_[index]) + " does not fit the image");
  if (a->linear.empty()) a->linear.resize(static_cast<std::size_t>(rs.width) * rs.height);
  const unsigned w = r.x1 - r.x0;
  for (unsigned y = r.y0; y < r.y1; ++y)
    std::copy_n(linear + static_cast<std::size_t>(y - r.y0) * w, w, a->linear.begin() + static_cast<std::ptrdiff_t>(static_cast<std::size_t>(y) * rs.width + r.x0));
  a->stats.rays += s.rays;
  a->stats.nodes_visited += s.nodes_visited;
  a->stats.tris_tested += s.tris_tested;
  ++a->returned;
  complete_frame_locked(index);
}

void RenderCoordinator::complete_frame_locked(std::size_t index) {
  auto& a = assembling_[index];
  if (!a->updated || a->returned < block_count(o_.render)) return;
  FrameStats s = a->stats;
  s.render_ms = a->started.ms();
  write_frame_files(o_, s.frame, a->linear);
  a->linear = {};
  done_[todo_[index]] = true;
  progress_locked(0, s);
  write_row_locked(s);
}

void RenderCoordinator::rank_failed(unsigned rank, const std::string& message) {
  const std::lock_guard<std::mutex> lock(m_);
  failures_.push_back("rank " + std::to_string(rank) + ": " + message);
}

FarmReport RenderCoordinator::finish() {
  const std::lock_guard<std::mutex> lock(m_);
  FarmReport r;
  if (!finished_ || (stats_ok_ && !rows_.empty())) {
    finished_ = true;
    try {
      emit_rows_locked();
    } catch (const std::exception& e) {
      failures_.push_back(e.what());
    }
  }
  r.stats_ok = stats_ok_;
  r.todo = todo_.size();
  r.rendered = rendered_;
  r.skipped = skipped_;
  r.failures = failures_;
  for (const std::size_t f : todo_)
    if (!done_[f]) r.missing.push_back(first_frame_ + f);
  return r;
}

std::string RenderCoordinator::balance_text() const {
  const std::lock_guard<std::mutex> lock(m_);
  std::string out;
  char b[96];
  for (std::size_t r = 0; r < load_.size(); ++r) {
    std::snprintf(b, sizeof b, "%srank %zu: %zu frames, %.2f s", r ? "; " : "", r, load_[r].frames, load_[r].ms / 1000.0);
    out += b;
  }
  return out;
}

}  // namespace atracer
