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
  if (fresh)
    if (const auto b = planned(f)) return enter_planned(f, *b);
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
  finish_update(s, f, t);
  return s;
}

void FrameRenderer::finish_update(FrameStats& s, std::size_t f, const Timer& t) {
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
}

std::optional<FrameRenderer::PlannedBuild> FrameRenderer::planned(std::size_t f) const {
  const auto it = planned_.find(f);
  if (it == planned_.end()) return std::nullopt;
  return it->second;
}

FrameStats FrameRenderer::enter_planned(std::size_t f, const PlannedBuild& b) {
  FrameStats s;
  s.frame = (o_.frames ? o_.frames->first : 0) + f;
  pending_.reset();
  const Timer t;
  // The tree one process holds here: built for b.build_frame (this frame, or
  // for a swap the frame the worker was given), then refitted to this one.
  frame_.load(scene_, b.build_frame);
  build_structure(*accel_, frame_.view(), o_.build);
  built_cost_ = accel_->sah_cost();
  if (b.build_frame != f) {
    frame_.load(scene_, f);
    accel_->refit(frame_.view());
  }
  since_build_ = 0;
  s.rebuilt = true;
  s.rebuild_reason = b.reason;
  finish_update(s, f, t);
  return s;
}

std::vector<std::size_t> FrameRenderer::plan_chunk_starts(const std::vector<std::size_t>& todo) {
  planned_.clear();
  std::vector<std::size_t> starts;
  if (!o_.rebuild_auto || (o_.async_rebuild && o_.async_lag == 0) || !accel_->supports_refit()) return starts;
  for (std::size_t i = 0; i < todo.size(); ++i) {
    const std::size_t f = todo[i];
    const std::size_t worker_frame = pending_ ? pending_->frame : f;
    const FrameStats s = update(f, i == 0);
    if (!s.rebuilt) continue;
    starts.push_back(f);
    planned_[f] = {s.rebuild_reason, s.rebuild_reason == RebuildReason::swap ? worker_frame : f};
  }
  pending_.reset();  // the frames are rendered from the first again
  current_.reset();
  since_build_ = 0;
  built_cost_ = 0;
  return starts;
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
  if (stats)
    for (const auto& w : stats->resume_warnings()) log << "warning: " << printable(w) << "\n";
  const std::vector<std::size_t> todo = frames_to_render(o, scene, &kept);
  if (!o.quiet) log_job_start(log, o, scene, renderer.accel(), todo.size());
  auto stopped = [&] { return stop && stop->load(); };
  FarmReport total;
  // --chunk cuts one process's job too: -fpb auto then builds where it would without chunks.
  const std::vector<std::size_t> starts = o.chunk > 0 && !o.distribute_tiles ? renderer.plan_chunk_starts(todo) : std::vector<std::size_t>{};
  do {
    RenderCoordinator coord(o, scene, todo, 1, stats ? &*stats : nullptr, log, !o.loop, std::exchange(kept, {}), starts);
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
