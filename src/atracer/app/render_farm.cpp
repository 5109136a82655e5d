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
  for (std::size_t f = 0; f < scene.rendered_frame_count(); ++f) {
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

RebuildPolicy rebuild_policy(const Options& o) {
  RebuildPolicy p;
  p.rule = !o.rebuild_auto ? RebuildPolicy::Rule::every
           : o.rebuild_rule_cost ? RebuildPolicy::Rule::cost
                                 : RebuildPolicy::Rule::threshold;
  p.every = o.rebuild_every;
  p.threshold = o.rebuild_threshold;
  p.async = o.async_rebuild;
  p.async_lag = o.async_lag;
  return p;
}

FrameRenderer::FrameRenderer(const Options& o, const Scene& scene)
    : o_(o), scene_(scene), updater_(scene, o.structure, o.build, rebuild_policy(o), {}, o.shutter),
      integrator_(make_integrator(o.render_mode, o.integrator)) {
  if (o.save) {
    std::error_code ec;
    fs::create_directories(o.out_dir, ec);
    if (ec) throw Error(o.out_dir, 0, "cannot create the output folder: " + ec.message());
  }
}

RenderSettings FrameRenderer::frame_settings() const {
  RenderSettings rs = o_.render;
  // A new random stream per frame, the same for any thread count, rank or block.
  rs.seed = (o_.frames ? o_.frames->first : 0) + *updater_.current_frame();
  return rs;
}

FrameStats FrameRenderer::update(std::size_t f, bool fresh) {
  const UpdateStats u = updater_.update(f, fresh);
  FrameStats s;
  s.frame = (o_.frames ? o_.frames->first : 0) + f;
  s.rebuilt = u.rebuilt;
  s.rebuild_reason = u.reason;
  s.sah_cost = u.sah_cost;
  s.update_ms = u.update_ms;
  s.node_bytes = u.memory.node_bytes;
  s.ref_bytes = u.memory.ref_bytes;
  s.triangle_bytes = u.memory.triangle_bytes;
  s.node_count = u.node_count;
  s.triangles = u.triangles;
  s.meshes_built = u.meshes_built;
  s.meshes_refitted = u.meshes_refitted;
  return s;
}

RenderContext FrameRenderer::context() const {
  const ShutterFrames* shutter = updater_.shutter_frames();
  RenderContext ctx(updater_.accel(), scene_, updater_.view(),
                    shutter ? shutter->open_camera() : scene_.camera_at(*updater_.current_frame()));
  if (shutter) ctx.set_motion(*updater_.motion(), shutter->close(), shutter->close_camera());
  return ctx;
}

FrameStats FrameRenderer::render_frame(std::size_t f, bool fresh) {
  FrameStats s = update(f, fresh);
  const RenderContext ctx = context();
  // The 8-bit image is encoded only where a PNG is written (-save), after
  // render_ms: a frame's three pow-and-round per pixel were 22% of a
  // 384x384 raycast frame of the hand before encode() took them from a table.
  const RenderResult r = render(ctx, *integrator_, frame_settings(), false);
  updater_.record_render_ms(r.ms);
  s.render_ms = r.ms;
  s.rays = r.stats.rays;
  s.nodes_visited = r.stats.nodes_visited;
  s.tris_tested = r.stats.tris_tested;
  write_frame_files(o_, s.frame, r.linear);
  return s;
}

TraversalStats FrameRenderer::render_block(unsigned block, std::vector<Vec3>& linear) const {
  if (!updater_.current_frame()) throw Error("render_block before update");
  const RenderSettings rs = frame_settings();
  const PixelRect r = block_rect(rs, block);
  linear.assign(static_cast<std::size_t>(r.x1 - r.x0) * (r.y1 - r.y0), Vec3{});
  const RenderContext ctx = context();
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
  log << "scene " << scene.name << ": " << scene.world_triangle_count() << " triangles, " << scene.rendered_frame_count()
      << " frames; structure " << accel.name() << "; " << o.render.width << "x" << o.render.height << ", "
      << o.render.threads << " thread(s)" << extra << "\n";
  if (o.resume)
    log << "resume: " << scene.rendered_frame_count() - todo << " frame(s) already whole in " << o.out_dir << ", " << todo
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
  // A job that is not one run over frames 0, 1, 2, ... (--chunk, --resume): the
  // builds of such a run are planned, so every row is what it would be.
  bool whole_run = o.chunk == 0;
  for (std::size_t i = 0; i < todo.size() && whole_run; ++i) whole_run = todo[i] == i;
  const std::vector<std::size_t> starts = whole_run ? std::vector<std::size_t>{} : renderer.plan(todo);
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
