// Bench's measurements (bench_internal.h): the thesis's experiments per scene
// and structure (build, refit, memory, render after rebuild and with refit,
// threads), the ray columns (primary, shadow, AO, diffuse, packet), the bins x
// max-leaf grid and the --animation runs; and run_bench, which runs them all.
#include <algorithm>
#include <cstdio>
#include <exception>
#include <memory>
#include <ostream>

#include "atracer/accel/accel.h"
#include "atracer/app/bench_internal.h"
#include "atracer/app/options.h"
#include "atracer/app/render_farm.h"
#include "atracer/render/integrators.h"
#include "atracer/scene/catalog.h"
#include "atracer/scene/instanced_frame.h"
#include "atracer/util/parallel.h"
#include "atracer/util/timer.h"

namespace atracer::bench_detail {

std::size_t Bench::run() {
  structures_ = o_.structures;
  if (structures_.empty())
    for (const auto& n : accel_names())
      if (n != "brute" && n != "embree-low" && n != "embree-high") structures_.push_back(n);
  if (!o_.baseline.empty() && std::find(structures_.begin(), structures_.end(), o_.baseline) == structures_.end()) {
    bool known = false;
    for (const auto& n : accel_names()) known = known || n == o_.baseline;
    if (known) structures_.push_back(o_.baseline);
    else { log_ << "bench: baseline '" << o_.baseline << "' is unavailable in this build; no ratios\n"; baseline_.clear(); }
  }
  if (baseline_.empty() && !o_.baseline.empty()) {
    for (const auto& n : accel_names()) if (n == o_.baseline) baseline_ = n;
  }
  const std::string root = o_.scene_root.empty() ? default_scene_root() : o_.scene_root;
  if (o_.scale) {
    scale(root);
    write_outputs();
    return figures_.size();
  }
  total_steps_ = o_.scenes.size() * structures_.size() + 1;
  for (const auto& name : o_.scenes) {
    Scene scene;
    try {
      scene = Catalog::builtin().load(name, root);
    } catch (const std::exception& e) {
      log_ << "bench: skipping scene " << name << ": " << e.what() << "\n";
      steps_ += structures_.size();
      continue;
    }
    if (o_.motion_blur && scene.instancing && scene.instancing->soupless) {
      log_ << "bench: skipping scene " << name << ": motion blur of a scene of instances alone is not built yet\n";
      steps_ += structures_.size();
      continue;
    }
    if (!o_.animation && scene.instancing && scene.instancing->soupless) {
      // The thesis's experiments build one soup: the forest's billion triangles are its instances' alone.
      log_ << "bench: skipping scene " << name << ": a scene of instances alone is measured by --animation\n";
      steps_ += structures_.size();
      continue;
    }
    scenes_done_.push_back(name);
    triangles_[name] = scene.world_triangle_count();
    if (o_.animation) animation(scene, name);
    else if (o_.motion_blur) motion_blur(scene, name);
    else {
      std::vector<std::string> measured;
      for (const auto& s : structures_)
        if (measure(scene, name, s)) measured.push_back(s);
      render_after_updates(scene, name, measured);
      rays_by_turns(scene, name, measured);
    }
  }
  if (!o_.animation && !o_.motion_blur) grid(root);
  write_outputs();
  return figures_.size();
}

void Bench::progress(const std::string& scene, const std::string& structure, const std::string& what) {
  const double elapsed = total_.ms() / 1000.0;
  const double left = steps_ > 0 ? elapsed / static_cast<double>(steps_) * static_cast<double>(total_steps_ - steps_) : 0.0;
  char buf[256];
  std::snprintf(buf, sizeof buf, "[%zu/%zu] %s / %s: %s (elapsed %.0f s, ~%.0f s left)", steps_ + 1, total_steps_,
                scene.c_str(), structure.c_str(), what.c_str(), elapsed, left);
  log_ << buf << "\n" << std::flush;
}

Figure& Bench::figure(const std::string& exp, const std::string& scene, const std::string& structure, const std::string& unit,
                      unsigned threads, const std::string& param) {
  figures_.push_back({exp, scene, structure, param, unit, threads, {}});
  return figures_.back();
}

BuildConfig Bench::config(unsigned threads) const {
  BuildConfig c;
  c.threads = threads;
  c.split = o_.split;
  c.quality = o_.quality;
  return c;
}

RenderSettings Bench::settings(unsigned threads) const {
  RenderSettings rs;
  rs.width = rs.height = o_.resolution;
  rs.threads = threads;
  return rs;
}

/// Every figure of one structure but tables 3.5 and 3.6 (render_after_updates);
/// false when this build cannot make it.
bool Bench::measure(const Scene& scene, const std::string& name, const std::string& structure) {
  std::unique_ptr<Accel> accel;
  try {
    accel = make_accel(structure);
  } catch (const std::exception& e) {
    log_ << "bench: skipping " << structure << ": " << e.what() << "\n";
    ++steps_;
    return false;
  }
  const std::size_t frames = std::min<std::size_t>(o_.frames, scene.frame_count());
  FrameData frame(scene, 0);
  progress(name, structure, "build (3.2), memory (3.4)");
  Figure& build = figure("build_ms", name, structure, "ms");
  repeat(build, [&] { const Timer t; accel->build(frame.view(), config()); return t.ms(); });
  const MemoryStats mem = accel->memory();
  figure("memory_kb", name, structure, "KB").reps = {static_cast<double>(mem.total()) / 1024.0};
  figure("bytes_per_tri", name, structure, "B").reps = {static_cast<double>(mem.total()) / static_cast<double>(scene.world_triangle_count())};
  figure("node_kb", name, structure, "KB").reps = {static_cast<double>(mem.node_bytes) / 1024.0};
  {
    // The same structure with ids in its leaves, where it honours the layout.
    BuildConfig c = config();
    c.leaf_layout = LeafLayout::index;
    auto indexed = make_accel(structure);
    indexed->build(frame.view(), c);
    if (indexed->leaf_layout() == LeafLayout::index)
      figure("bytes_per_tri_index", name, structure, "B").reps = {static_cast<double>(indexed->memory().total()) /
                                                                  static_cast<double>(scene.triangle_count())};
  }

  if (accel->supports_refit() && scene.topologies.empty()) {  // a changing topology cannot be refitted across
    progress(name, structure, "refit (3.3)");
    Figure& refit = figure("refit_ms", name, structure, "ms");
    for (std::size_t f = 0; f < std::max<std::size_t>(frames, o_.reps + 1); ++f) {
      frame.load(scene, f % frames);
      const Timer t;
      accel->refit(frame.view());
      if (f > 0) refit.reps.push_back(t.ms());
    }
  }

  // Table 3.10 and ray throughput, on frame 0.
  const auto integrator = make_integrator("raycast");
  frame.load(scene, 0);
  accel->build(frame.view(), config());
  const RenderContext ctx(*accel, scene, frame.view(), scene.camera_at(0));
  for (unsigned th : o_.threads) {
    progress(name, structure, "threads " + std::to_string(th) + ": build, render (3.10)");
    // The tree does not depend on the build threads, so ctx stays valid.
    Figure& build_th = figure("build_threads_ms", name, structure, "ms", th);
    repeat(build_th, [&] { const Timer t; accel->build(frame.view(), config(th)); return t.ms(); });
    Figure& by_threads = figure("render_threads_ms", name, structure, "ms", th);
    repeat(by_threads, [&] { return render(ctx, *integrator, settings(th)).ms; });
  }
  ++steps_;
  return true;
}

/// Tables 3.5 (and 3.7's triangle rate) and 3.6: render ms per frame after
/// a rebuild, and with a refit between rebuilds every 4 frames, one
/// thread. Each frame is rendered by every structure in turn, so a slow
/// spell of the machine falls on all of them alike and their ratios hold
/// (measured one structure after another, sbih2 over sbvh moved by up to
/// 0.8x between runs on a shared machine).
void Bench::render_after_updates(const Scene& scene, const std::string& name, const std::vector<std::string>& structures) {
  if (structures.empty()) return;
  const std::size_t frames = std::min<std::size_t>(o_.frames, scene.frame_count());
  const auto integrator = make_integrator("raycast");
  progress(name, "every structure", "render after rebuild (3.5, 3.7), with refit (3.6), frame by frame");
  struct Run {
    std::unique_ptr<Accel> accel;
    Figure *rebuild, *tri_rate, *refit4;
    const FrameTopology* built = nullptr;  ///< The triangles of the frame its tree was last built for.
  };
  std::vector<Run> runs;
  for (const auto& s : structures) {
    Run r{make_accel(s), &figure("render_rebuild_ms", name, s, "ms"), &figure("tri_tests_per_s", name, s, "M/s"),
          &figure("render_refit4_ms", name, s, "ms"), nullptr};
    runs.push_back(std::move(r));
  }
  // A scene of fewer frames than --reps (a static one: one) goes round
  // again, so that every median is of at least --reps renders.
  const std::size_t renders = std::max<std::size_t>(frames, o_.reps);
  FrameData frame(scene, 0);
  for (std::size_t i = 0; i < renders; ++i) {
    const std::size_t f = i % frames;
    frame.load(scene, f);
    for (Run& run : runs) {
      run.accel->build(frame.view(), config());
      run.built = scene.topology_at(f);
      const RenderContext ctx(*run.accel, scene, frame.view(), scene.camera_at(f));
      const RenderResult r = render(ctx, *integrator, settings(1));
      run.rebuild->reps.push_back(r.ms);
      // Structures without traversal counters (Embree) report none: no figure rather than a zero.
      if (r.stats.tris_tested > 0) run.tri_rate->reps.push_back(static_cast<double>(r.stats.tris_tested) / (r.ms * 1000.0));
    }
  }
  // Table 3.6: each structure's own tree, refitted for three frames of four.
  for (std::size_t i = 0; i < renders; ++i) {
    const std::size_t f = i % frames;
    frame.load(scene, f);
    for (Run& run : runs) {
      // i, not f: after a wrap the rhythm stays one rebuild in four.
      if (i % 4 == 0 || !run.accel->supports_refit() || scene.topology_at(f) != run.built) {
        run.accel->build(frame.view(), config());
        run.built = scene.topology_at(f);
      } else {
        run.accel->refit(frame.view());
      }
      const RenderContext ctx(*run.accel, scene, frame.view(), scene.camera_at(f));
      run.refit4->reps.push_back(render(ctx, *integrator, settings(1)).ms);
    }
  }
}

// ------------------------------------------------------------ animation

/// The policies of the animation experiment: -fpb 1, 4 and auto, and
/// "async" (-fpb auto --async-rebuild ready, the worker's build on one
/// thread); Embree's modes are `embree`/`embree-high` rebuilt every frame
/// and `embree-low` refitted throughout ("refit").
std::vector<std::string> Bench::policies(const std::string& structure, bool can_refit) {
  if (structure == "embree-low") return {"refit"};
  if (!can_refit) return {"1"};
  return {std::begin(kOurPolicies), std::end(kOurPolicies)};
}

/// Total update and render ms of one run over the first `frames` frames.
Bench::AnimationSums Bench::animation_run(const Scene& scene, const std::string& structure, const std::string& mode,
                                          const std::string& policy, unsigned th, std::size_t frames) const {
  Options o;
  o.structure = structure;
  o.render_mode = mode;
  o.quiet = true;
  o.render = settings(th);
  o.build = config(th);
  o.integrator.ao_samples = 4;  // as the bench's AO rays: 4 per hit
  o.rebuild_auto = policy == "auto" || policy == "async";
  o.rebuild_every = policy == "4" ? 4 : policy == "refit" ? 1000000000u : 1;
  if (policy == "async") {
    o.async_rebuild = true;  // "ready": swapped in at the first frame that finds it built
    o.async_lag = 0;
    o.build.threads = 1;     // the worker's build leaves the render threads their cores
  }
  FrameRenderer r(o, scene);
  AnimationSums sums;
  for (std::size_t f = 0; f < frames; ++f) {
    const FrameStats s = r.render_frame(f, f == 0);
    sums.update_ms += s.update_ms;
    sums.render_ms += s.render_ms;
    sums.bytes = std::max(sums.bytes, static_cast<double>(s.node_bytes + s.ref_bytes + s.triangle_bytes));
    if (f == 0) sums.first_update_ms = s.update_ms;
    sums.rays += static_cast<double>(s.rays);
  }
  return sums;
}

void Bench::animation(const Scene& scene, const std::string& name) {
  const std::size_t frames = std::min<std::size_t>(o_.animation_frames, scene.frame_count());
  animation_frames_[name] = frames;
  // One run first, not measured: the scene's pages and the thread pool warm.
  if (!structures_.empty()) {
    try { animation_run(scene, structures_.front(), "raycast", "1", o_.threads.front(), frames); } catch (const std::exception&) {}
  }
  std::vector<std::string> list = structures_;
  if (std::find(list.begin(), list.end(), "embree") != list.end())
    for (const char* e : {"embree-high", "embree-low"})
      if (std::find(list.begin(), list.end(), e) == list.end()) list.push_back(e);
  // Every run of the scene (structure, threads, mode, policy), then each
  // repetition taken by all of them in turn, as the ray columns are: one
  // after another, a slow spell of the shared machine fell on one side of
  // the best-against-best ratio.
  // A scene of instances runs twice: through its two levels (ours, or
  // Embree's for embree*), and flattened to its soup (param suffix /flat).
  // A scene of instances alone (the forest's billion triangles) runs
  // flattened only where its soup fits in memory.
  Scene flat;
  bool flattened_too = false;
  const bool soupless = scene.instancing && scene.instancing->soupless;
  if (scene.instancing) {
    try {
      flat = scene;
      flatten_instances(flat);
      flattened_too = true;
    } catch (const std::exception& e) {  // an Error of the memory check, or bad_alloc past it
      flat = Scene{};
      log_ << "bench: " << name << " runs through its instances only: " << e.what() << "\n";
    }
  }
  struct Run {
    std::string structure, policy;
    unsigned threads;
    const char* mode;
    const Scene* scene;
    Figure *total, *render_only, *update, *bytes;
    Figure *first_update = nullptr, *mrays = nullptr;  ///< Scenes of instances alone.
  };
  std::vector<Run> runs;
  for (const auto& structure : list) {
    bool can_refit = false;
    try { can_refit = make_accel(structure)->supports_refit(); } catch (const std::exception& e) {
      log_ << "bench: skipping " << structure << ": " << e.what() << "\n";
      continue;
    }
    for (unsigned th : o_.threads)
      for (const char* mode : kAnimationModes)
        for (const bool flattened : {false, true}) {
          if (flattened && !flattened_too) continue;
          for (const auto& policy : policies(structure, can_refit)) {
            const std::string param = std::string(mode) + "/" + policy + (flattened ? "/flat" : "");
            runs.push_back({structure, policy, th, mode, flattened ? &flat : &scene, &figure("animation_ms", name, structure, "ms", th, param),
                            &figure("animation_render_ms", name, structure, "ms", th, param),
                            &figure("animation_update_ms", name, structure, "ms", th, param),
                            &figure("animation_bytes", name, structure, "bytes", th, param)});
            if (soupless && !flattened) {
              runs.back().first_update = &figure("animation_first_update_ms", name, structure, "ms", th, param);
              runs.back().mrays = &figure("animation_mrays", name, structure, "Mrays/s", th, param);
            }
          }
        }
  }
  for (unsigned rep = 0; rep < o_.reps; ++rep)
    for (const Run& run : runs) {
      progress(name, run.structure, std::string("animation, ") + run.mode + ", -fpb " + run.policy + ", " +
                                        std::to_string(run.threads) + " thread(s), " + std::to_string(frames) + " frames" +
                                        (run.scene == &flat ? ", flattened" : "") + ", run " + std::to_string(rep + 1) + " of " +
                                        std::to_string(o_.reps));
      const AnimationSums a = animation_run(*run.scene, run.structure, run.mode, run.policy, run.threads, frames);
      run.total->reps.push_back(a.update_ms + a.render_ms);
      run.render_only->reps.push_back(a.render_ms);
      run.update->reps.push_back(a.update_ms);
      run.bytes->reps.push_back(a.bytes);
      if (run.first_update) run.first_update->reps.push_back(a.first_update_ms);
      if (run.mrays) run.mrays->reps.push_back(a.render_ms > 0 ? a.rays / (a.render_ms * 1e3) : 0.0);
    }
  steps_ += structures_.size();
}

// ------------------------------------------------------------ rays

/// The ray columns, Mrays/s: camera rays, shadow rays to the light, AO
/// rays (4 per hit), one diffuse bounce (closest hit), and the camera rays
/// and their shadow rays through the batch calls. Every structure traces
/// the same ray sets (made from the baseline's hits, else the first
/// structure's), and each repetition is taken by every structure in turn,
/// as tables 3.5 and 3.6 are: measured one structure after another, a
/// slow spell of the shared machine fell on one of them, and one cell's
/// ratio to Embree read 0.69x-1.28x in three runs of the same binary.
void Bench::rays_by_turns(const Scene& scene, const std::string& name, const std::vector<std::string>& structures) {
  if (structures.empty()) return;
  const FrameData frame(scene, 0);
  std::vector<std::unique_ptr<Accel>> accels;
  std::vector<RenderContext> ctxs;
  std::size_t source = 0;
  for (const auto& s : structures) {
    if (s == baseline_) source = accels.size();
    accels.push_back(make_accel(s));
    accels.back()->build(frame.view(), config());
  }
  ctxs.reserve(accels.size());
  for (const auto& a : accels) ctxs.emplace_back(*a, scene, frame.view(), scene.camera_at(0));
  const RaySets sets = ray_sets(ctxs[source]);
  for (unsigned th : o_.threads) {
    progress(name, "every structure", "threads " + std::to_string(th) + ": primary/shadow/AO/diffuse/packet rays, in turns");
    for (const auto& kind : sets.kinds()) {
      if (kind.rays->empty()) continue;
      std::vector<Figure*> figs;
      figs.reserve(structures.size());
      for (const auto& s : structures) figs.push_back(&figure(kind.experiment, name, s, "Mrays/s", th));
      for (const auto& ctx : ctxs) (void)rate(ctx, *kind.rays, kind.mode, th);  // warm-up
      for (unsigned r = 0; r < o_.reps; ++r)
        for (std::size_t k = 0; k < ctxs.size(); ++k) figs[k]->reps.push_back(rate(ctxs[k], *kind.rays, kind.mode, th));
    }
  }
}

/// Mrays/s of `ctx`'s structure on `rs` in `mode`, on `th` threads.
double Bench::rate(const RenderContext& ctx, const std::vector<Ray>& rs, Mode mode, unsigned th) {
  const std::size_t chunk = 2048;  // a multiple of 16: batches break only at chunk ends
  const Timer t;
  parallel_for((rs.size() + chunk - 1) / chunk, th, [&](std::size_t c, unsigned) {
    const std::size_t begin = c * chunk, end = std::min(rs.size(), (c + 1) * chunk);
    thread_local std::vector<Ray> batch(chunk);
    thread_local std::vector<Hit> batch_hits(chunk);
    thread_local std::vector<std::uint8_t> batch_occ(chunk);
    if (mode == Mode::ClosestBatch) {
      std::copy(rs.begin() + static_cast<std::ptrdiff_t>(begin), rs.begin() + static_cast<std::ptrdiff_t>(end), batch.begin());
      ctx.accel.intersect_batch(std::span<Ray>(batch.data(), end - begin), std::span<Hit>(batch_hits.data(), end - begin));
    } else if (mode == Mode::AnyBatch) {
      ctx.accel.occluded_batch(std::span<const Ray>(rs.data() + begin, end - begin),
                               std::span<std::uint8_t>(batch_occ.data(), end - begin));
    } else {
      for (std::size_t i = begin; i < end; ++i) {
        if (mode == Mode::Closest) { Ray r = rs[i]; Hit h; ctx.accel.intersect(r, h); }
        else ctx.accel.occluded(rs[i]);
      }
    }
  });
  return static_cast<double>(rs.size()) / std::max(t.ms(), 1e-6) / 1000.0;
}

/// The ray sets, from `ctx`'s structure's hits.
Bench::RaySets Bench::ray_sets(const RenderContext& ctx) const {
  RaySets sets;
  sets.primary.resize(static_cast<std::size_t>(o_.resolution) * o_.resolution);
  const PinholeCamera cam(ctx.camera, o_.resolution, o_.resolution);
  for (unsigned y = 0; y < o_.resolution; ++y)
    for (unsigned x = 0; x < o_.resolution; ++x)
      sets.primary[static_cast<std::size_t>(y) * o_.resolution + x] = cam.ray(static_cast<float>(x) + 0.5f, static_cast<float>(y) + 0.5f);
  Rng rng(12345);
  const float ao_len = 0.25f * ctx.diagonal;
  // The offset hit point of ray r (traced to its hit h) and its normal facing r.
  auto hit_point = [&](const Ray& r, const Hit& h, Vec3& n) {
    n = geometric_normal(ctx.view, h.prim);
    if (dot(n, r.dir) > 0) n = -n;
    return r.org + r.dir * h.t + n * ctx.epsilon;
  };
  for (const Ray& r0 : sets.primary) {
    Ray r = r0;
    Hit h;
    if (!ctx.accel.intersect(r, h)) continue;
    Vec3 n;
    const Vec3 p = hit_point(r, h, n);
    sets.shadow.push_back({p, 0.0f, ctx.scene.light.position - p, 1.0f});
    for (int k = 0; k < 4; ++k) sets.ao.push_back({p, 0.0f, sample_cosine_hemisphere(n, rng), ao_len});
    sets.diffuse.push_back({p, 0.0f, sample_cosine_hemisphere(n, rng), kInfinity});
  }
  // The packet columns: the same camera rays in 4x4 pixel blocks (the
  // order the renderer's packets take), and the shadow rays of those that
  // hit, in that order, each set traced through the batch calls.
  sets.blocked.reserve(sets.primary.size());
  for (unsigned by = 0; by < o_.resolution; by += 4)
    for (unsigned bx = 0; bx < o_.resolution; bx += 4)
      for (unsigned y = by; y < std::min(by + 4, o_.resolution); ++y)
        for (unsigned x = bx; x < std::min(bx + 4, o_.resolution); ++x) sets.blocked.push_back(sets.primary[static_cast<std::size_t>(y) * o_.resolution + x]);
  {
    std::vector<Ray> traced = sets.blocked;
    std::vector<Hit> hits(traced.size());
    ctx.accel.intersect_batch(traced, hits);
    for (std::size_t i = 0; i < traced.size(); ++i) {
      if (!(traced[i].tmax < sets.blocked[i].tmax)) continue;
      Vec3 n;
      const Vec3 p = hit_point(traced[i], hits[i], n);
      sets.blocked_shadow.push_back({p, 0.0f, ctx.scene.light.position - p, 1.0f});
    }
  }
  return sets;
}

void Bench::grid(const std::string& root) {
  const std::string scene_name = o_.grid_scene.empty() ? (scenes_done_.empty() ? std::string() : scenes_done_.front()) : o_.grid_scene;
  if (scene_name.empty()) return;
  std::unique_ptr<Accel> accel;
  try { accel = make_accel(o_.grid_structure); } catch (const std::exception& e) { log_ << "bench: no grid: " << e.what() << "\n"; return; }
  const Scene scene = Catalog::builtin().load(scene_name, root);
  const FrameData frame(scene, 0);
  const auto integrator = make_integrator("raycast");
  progress(scene_name, o_.grid_structure, "bins x max-leaf grid (3.8, 3.9)");
  for (unsigned bins : o_.grid_bins)
    for (unsigned mlt : o_.grid_mlt) {
      BuildConfig c = config();
      c.bins = bins;
      c.max_leaf = mlt;
      const std::string param = std::to_string(bins) + "x" + std::to_string(mlt);
      Figure& b = figure("grid_build_ms", scene_name, o_.grid_structure, "ms", 1, param);
      repeat(b, [&] { const Timer t; accel->build(frame.view(), c); return t.ms(); });
      const RenderContext ctx(*accel, scene, frame.view(), scene.camera);
      Figure& r = figure("grid_render_ms", scene_name, o_.grid_structure, "ms", 1, param);
      repeat(r, [&] { return render(ctx, *integrator, settings(1)).ms; });
    }
  ++steps_;
}

}  // namespace atracer::bench_detail

namespace atracer {

std::size_t run_bench(const BenchOptions& options, std::ostream& log) { return bench_detail::Bench(options, log).run(); }

}  // namespace atracer
