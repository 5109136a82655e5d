#include "atracer/app/render_farm.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <utility>
#include <cstdio>
#include <filesystem>
#include <ostream>

#include "atracer/app/render_job.h"
#include "atracer/util/file_io.h"
#include "atracer/util/parse.h"

namespace fs = std::filesystem;

namespace atracer {

std::string frame_png_path(const std::string& dir, std::size_t frame) {
  char name[32];
  std::snprintf(name, sizeof name, "frame_%05zu.png", frame);
  return (fs::path(dir) / name).string();
}

namespace {
std::string exr_path(const std::string& dir, std::size_t frame) {
  std::string p = frame_png_path(dir, frame);
  p.replace(p.size() - 4, 4, ".exr");
  return p;
}
}  // namespace

bool frame_files_whole(const Options& o, std::size_t frame) {
  const unsigned w = o.render.width, h = o.render.height;
  try {
    const Image png = read_image(frame_png_path(o.out_dir, frame));
    if (png.width != w || png.height != h) return false;
    if (o.exr) {
      unsigned ew = 0, eh = 0;
      (void)read_exr(exr_path(o.out_dir, frame), ew, eh);
      if (ew != w || eh != h) return false;
    }
    return true;
  } catch (const Interrupted&) {
    throw;
  } catch (const Error&) {  // absent, cut short or not an image: rendered again
    return false;
  }
}

std::map<std::size_t, std::string> resume_rows(const Options& o, StatsWriter* stats) {
  if (!o.resume || !stats || o.loop || !fs::is_regular_file(o.stats_file)) return {};
  return stats->existing_rows();
}

std::vector<std::size_t> frames_to_render(const Options& o, const Scene& scene,
                                          const std::map<std::size_t, std::string>* rows) {
  const std::size_t first = o.frames ? o.frames->first : 0;
  const bool need_row = rows && o.resume && fs::is_regular_file(o.stats_file);
  std::vector<std::size_t> todo;
  for (std::size_t f = 0; f < scene.frame_count(); ++f) {
    if (o.resume) check_interrupt(o.out_dir);
    const bool skip = o.resume && (!need_row || rows->count(first + f)) && frame_files_whole(o, first + f);
    if (!skip) todo.push_back(f);
  }
  return todo;
}

unsigned block_count(const RenderSettings& s) {
  const unsigned edge = 4 * s.tile;
  return ((s.width + edge - 1) / edge) * ((s.height + edge - 1) / edge);
}

PixelRect block_rect(const RenderSettings& s, unsigned block) {
  const unsigned edge = 4 * s.tile, per_row = (s.width + edge - 1) / edge;
  const unsigned x0 = (block % per_row) * edge, y0 = (block / per_row) * edge;
  return PixelRect{x0, y0, std::min(x0 + edge, s.width), std::min(y0 + edge, s.height)};
}

void write_frame_files(const Options& o, std::size_t frame, const std::vector<Vec3>& linear) {
  if (o.save) write_png(frame_png_path(o.out_dir, frame), encode_image(linear, o.render.width, o.render.height, o.render.tonemap));
  if (o.exr) write_exr(exr_path(o.out_dir, frame), o.render.width, o.render.height, linear);
}

// ---------------------------------------------------------------- FrameRenderer

bool refit_past_threshold(const Options& o, const Accel& a, double built_cost) {
  return o.rebuild_auto && built_cost > 0 && a.sah_cost() > o.rebuild_threshold * built_cost;
}

FrameRenderer::FrameRenderer(const Options& o, const Scene& scene)
    : o_(o), scene_(scene), accel_(make_accel(o.structure)), integrator_(make_integrator(o.render_mode, o.integrator)),
      frame_(scene, 0) {
  if (o.save) {
    std::error_code ec;
    fs::create_directories(o.out_dir, ec);
    if (ec) throw Error(o.out_dir, 0, "cannot create the output folder: " + ec.message());
  }
}

RenderSettings FrameRenderer::frame_settings() const {
  RenderSettings rs = o_.render;
  // A new random stream per frame, the same for any thread count, rank or block.
  rs.seed = (o_.frames ? o_.frames->first : 0) + *current_;
  return rs;
}

FrameStats FrameRenderer::update(std::size_t f, bool fresh) {
  FrameStats s;
  s.frame = (o_.frames ? o_.frames->first : 0) + f;
  const bool follows = current_ && *current_ + 1 == f;
  const std::size_t period = o_.rebuild_every;
  if ((fresh || !follows) && period > 1 && f % period != 0 && accel_->supports_refit()) {
    // A chunk or a --resume run that starts inside a -fpb period: build at
    // the period's first frame and refit up to f, as one process would have.
    (void)update(f - f % period, true);
    for (std::size_t g = f - f % period + 1; g < f; ++g) (void)update(g, false);
    fresh = false;
  }
  frame_.load(scene_, f);
  const bool after = current_ && *current_ + 1 == f;
  const Timer t;
  using R = RebuildReason;
  R reason = !accel_->supports_refit() ? R::no_refit
             : fresh || !current_     ? R::start
             : !after                 ? R::gap
             : !o_.rebuild_auto && since_build_ >= o_.rebuild_every ? R::period
                                                                    : R::none;
  if (reason != R::none) pending_.reset();  // a build now: the worker's tree (waited for) is not needed
  bool async_started = false;
  if (reason == R::none && pending_ && swap_due(f)) {
    // --async-rebuild: the worker's tree, built for an earlier frame, refitted to this one.
    auto [tree, cost] = pending_->tree.get();  // rethrows the worker's error
    pending_.reset();
    accel_ = std::move(tree);
    accel_->refit(frame_.view());
    built_cost_ = cost;
    reason = R::swap;
  } else if (reason == R::none) {
    accel_->refit(frame_.view());
    // -fpb auto: a refit that left the tree much worse than the last build is
    // followed at once by a build, so no frame renders with such a tree; or,
    // with --async-rebuild, by a build on a worker while frames go on.
    if (refit_past_threshold(o_, *accel_, built_cost_)) {
      if (!o_.async_rebuild) reason = R::sah;
      else if (!pending_) { start_async_build(f); async_started = true; }
    }
  }
  if (reason == R::swap) {
    since_build_ = 0;
    s.rebuilt = true;
    s.rebuild_reason = reason;
  } else if (reason != R::none) {
    build_structure(*accel_, frame_.view(), o_.build);
    built_cost_ = accel_->sah_cost();
    since_build_ = 0;
    s.rebuilt = true;
    s.rebuild_reason = reason;
  } else {
    s.rebuilt = false;
    if (async_started) s.rebuild_reason = R::async;
  }
  s.sah_cost = accel_->sah_cost();
  ++since_build_;
  current_ = f;
  s.update_ms = t.ms();
  const MemoryStats mem = accel_->memory();
  s.node_bytes = mem.node_bytes;
  s.ref_bytes = mem.ref_bytes;
  s.triangle_bytes = mem.triangle_bytes;
  s.node_count = accel_->node_count();
  s.triangles = scene_.triangle_count();
  return s;
}

void FrameRenderer::start_async_build(std::size_t f) {
  // The worker owns copies of what it reads: this frame's positions (frame_
  // moves on) and the settings.
  auto tree = std::async(std::launch::async, [data = frame_, name = o_.structure, config = o_.build] {
    std::unique_ptr<Accel> a = make_accel(name);
    build_structure(*a, data.view(), config);
    const double cost = a->sah_cost();
    return std::pair<std::unique_ptr<Accel>, double>{std::move(a), cost};
  });
  pending_ = Pending{std::move(tree), f};
}

bool FrameRenderer::swap_due(std::size_t f) const {
  if (o_.async_lag > 0) return f >= pending_->frame + o_.async_lag;
  return pending_->tree.wait_for(std::chrono::seconds(0)) == std::future_status::ready;
}

FrameStats FrameRenderer::render_frame(std::size_t f, bool fresh) {
  FrameStats s = update(f, fresh);
  const RenderContext ctx(*accel_, scene_, frame_.view(), scene_.camera_at(f));
  // The 8-bit image is encoded only where a PNG is written (-save), after
  // render_ms: a frame's three pow-and-round per pixel were 22% of a
  // 384x384 raycast frame of the hand before encode() took them from a table.
  const RenderResult r = render(ctx, *integrator_, frame_settings(), false);
  s.render_ms = r.ms;
  s.rays = r.stats.rays;
  s.nodes_visited = r.stats.nodes_visited;
  s.tris_tested = r.stats.tris_tested;
  write_frame_files(o_, s.frame, r.linear);
  return s;
}

TraversalStats FrameRenderer::render_block(unsigned block, std::vector<Vec3>& linear) const {
  if (!current_) throw Error("render_block before update");
  const RenderSettings rs = frame_settings();
  const PixelRect r = block_rect(rs, block);
  linear.assign(static_cast<std::size_t>(r.x1 - r.x0) * (r.y1 - r.y0), Vec3{});
  const RenderContext ctx(*accel_, scene_, frame_.view(), scene_.camera_at(*current_));
  return render_rect(ctx, *integrator_, rs, r, linear.data(), nullptr, r.x1 - r.x0);
}

// ---------------------------------------------------------------- ChunkQueue

ChunkQueue::ChunkQueue(const std::vector<std::size_t>& todo, unsigned rebuild_every, unsigned ranks, unsigned chunk)
    : ranks_(std::max(1u, ranks)) {
  const std::size_t period = std::max(1u, rebuild_every);
  for (const std::size_t f : todo) {
    if (periods_.empty() || periods_.back().back() / period != f / period) periods_.emplace_back();
    periods_.back().push_back(f);
  }
  periods_per_chunk_ = chunk == 0 ? 0 : static_cast<unsigned>((chunk + period - 1) / period);
}

std::vector<std::size_t> ChunkQueue::next() {
  const std::size_t left = periods_.size() - next_;
  std::size_t take = left;
  if (ranks_ > 1 || periods_per_chunk_ > 0)
    take = periods_per_chunk_ > 0 ? periods_per_chunk_ : std::max<std::size_t>(1, left / (2 * ranks_));
  take = std::min(take, left);
  std::vector<std::size_t> chunk;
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
                                     std::map<std::size_t, std::string> kept)
    : o_(o), first_frame_(o.frames ? o.frames->first : 0), scene_frames_(scene.frame_count()), todo_(std::move(todo)),
      chunks_(todo_, o.rebuild_every, ranks, o.chunk), stats_(stats), log_(log), ordered_(ordered),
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

// ---------------------------------------------------------------- one process

void render_share(RenderCoordinator& coord, FrameRenderer& renderer, const Options& o, const std::atomic<bool>* stop) {
  auto stopped = [&] { return stop && stop->load(); };
  const std::vector<std::size_t>& todo = coord.todo();
  if (o.distribute_tiles) {
    std::vector<Vec3> block;
    for (std::size_t i = 0; i < todo.size() && !stopped(); ++i) {
      coord.frame_updated(i, renderer.update(todo[i], i == 0));
      for (long b; (b = coord.next_block(0, i)) >= 0;) {
        const TraversalStats s = renderer.render_block(static_cast<unsigned>(b), block);
        coord.block_done(0, i, static_cast<unsigned>(b), block.data(), block.size(), s);
      }
    }
  } else {
    for (auto chunk = coord.next_chunk(0); !chunk.empty() && !stopped(); chunk = coord.next_chunk(0))
      for (std::size_t i = 0; i < chunk.size() && !stopped(); ++i) coord.frame_done(0, renderer.render_frame(chunk[i], i == 0));
  }
}

void log_job_start(std::ostream& log, const Options& o, const Scene& scene, const Accel& accel, std::size_t todo,
                   const std::string& extra) {
  log << "scene " << scene.name << ": " << scene.triangle_count() << " triangles, " << scene.frame_count()
      << " frames; structure " << accel.name() << "; " << o.render.width << "x" << o.render.height << ", "
      << o.render.threads << " thread(s)" << extra << "\n";
  if (o.resume)
    log << "resume: " << scene.frame_count() - todo << " frame(s) already whole in " << o.out_dir << ", " << todo
        << " to render\n";
}

FarmReport run_render_job(const Options& o, std::ostream& log, const std::atomic<bool>* stop) {
  check_outputs_are_not_inputs(o);
  o.build.validate();
  o.render.validate();
  const Scene scene = load_scene_for(o);
  for (const auto& w : scene.warnings) log << "warning: " << printable(w) << "\n";
  FrameRenderer renderer(o, scene);
  std::optional<StatsWriter> stats;
  if (!o.stats_file.empty())
    stats.emplace(o.stats_file, renderer.accel().name(), scene.name, o.render.threads, o.render.width, o.render.height);
  std::map<std::size_t, std::string> kept = resume_rows(o, stats ? &*stats : nullptr);
  const std::vector<std::size_t> todo = frames_to_render(o, scene, &kept);
  if (!o.quiet) log_job_start(log, o, scene, renderer.accel(), todo.size());
  auto stopped = [&] { return stop && stop->load(); };
  FarmReport total;
  do {
    RenderCoordinator coord(o, scene, todo, 1, stats ? &*stats : nullptr, log, !o.loop, std::exchange(kept, {}));
    try {
      render_share(coord, renderer, o, stop);
    } catch (...) {
      (void)coord.finish();  // the rows held back (kept rows of later frames) are written before the error goes on
      throw;
    }
    const FarmReport r = coord.finish();
    total.rendered += r.rendered;
    total.skipped = r.skipped;
    total.missing = r.missing;
  } while (o.loop && !stopped());
  return total;
}

}  // namespace atracer
