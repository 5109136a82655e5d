// `atracer bench --motion-blur` (issue 47): motion-blur rays (primary,
// shadow, diffuse) at random times through each structure's motion blur,
// against Embree's, and the cost of one blurred frame against its sub-frames
// rendered one by one.
#include <algorithm>
#include <ostream>

#include "atracer/accel/motion_accel.h"
#include "atracer/accel/two_level/instanced_accel.h"
#include "atracer/anim/shutter.h"
#include "atracer/app/bench_internal.h"
#include "atracer/core/motion.h"
#include "atracer/render/integrators.h"
#include "atracer/util/parallel.h"
#include "atracer/util/rng.h"

namespace atracer::bench_detail {

namespace {

/// The column of bvh8's two levels over a scene's instances.
constexpr const char* kTwoLevels = "bvh8-2l";

/// Rays at their times.
struct TimedSet {
  std::vector<Ray> rays;
  std::vector<float> times;
};

/// Mrays/s of `a` on `set` (closest hit, or any hit), on `th` threads.
double motion_rate(const MotionAccel& a, const TimedSet& set, bool any, unsigned th) {
  const std::size_t chunk = 2048;
  const Timer t;
  parallel_for((set.rays.size() + chunk - 1) / chunk, th, [&](std::size_t c, unsigned) {
    const std::size_t end = std::min(set.rays.size(), (c + 1) * chunk);
    for (std::size_t i = c * chunk; i < end; ++i) {
      if (any) {
        (void)a.occluded_at(set.rays[i], set.times[i]);
      } else {
        Ray r = set.rays[i];
        Hit h;
        (void)a.intersect_at(r, set.times[i], h);
      }
    }
  });
  return static_cast<double>(set.rays.size()) / std::max(t.ms(), 1e-6) / 1000.0;
}

}  // namespace

void Bench::motion_blur(const Scene& scene, const std::string& name) {
  // The shutter of the animation's middle frame, open for the whole interval.
  const std::size_t frame = scene.frame_count() > 1 ? (scene.frame_count() - 1) / 2 : 0;
  ShutterFrames shutter(Shutter{1.0f, 0.0f});
  shutter.load(scene, frame);
  const SceneView open = shutter.open(), close = shutter.close();
  animation_frames_[name] = frame;
  // The ray sets, from the reference's hits: camera rays at uniform random
  // times, and from each hit a shadow ray and a diffuse ray at its time.
  auto reference = make_motion_accel("bvh8");
  reference->build_motion(open, close, config());
  RenderContext ctx(*reference, scene, open, shutter.open_camera());
  ctx.set_motion(*reference, close, shutter.close_camera());
  TimedSet primary, shadow, diffuse;
  const PinholeCamera cam(ctx.camera, o_.resolution, o_.resolution);
  Rng rng(2026);
  for (unsigned y = 0; y < o_.resolution; ++y)
    for (unsigned x = 0; x < o_.resolution; ++x) {
      primary.rays.push_back(cam.ray(static_cast<float>(x) + 0.5f, static_cast<float>(y) + 0.5f));
      primary.times.push_back(rng.uniform());
    }
  for (std::size_t i = 0; i < primary.rays.size(); ++i) {
    Ray r = primary.rays[i];
    Hit h;
    ctx.time = primary.times[i];
    if (!ctx.intersect(r, h, nullptr)) continue;
    Vec3 n = geometric_normal(ctx, h.prim);
    if (dot(n, r.dir) > 0) n = -n;
    const Vec3 p = r.org + r.dir * h.t + n * ctx.epsilon;
    shadow.rays.push_back({p, 0.0f, ctx.scene.light.position - p, 1.0f});
    shadow.times.push_back(ctx.time);
    diffuse.rays.push_back({p, 0.0f, sample_cosine_hemisphere(n, rng), kInfinity});
    diffuse.times.push_back(ctx.time);
  }
  // The structures that blur, built alike; measured in turns, as the ray columns are.
  std::vector<std::pair<std::string, std::unique_ptr<MotionAccel>>> built;
  for (const auto& s : structures_) {
    std::unique_ptr<MotionAccel> a;
    try {
      a = make_motion_accel(s);
    } catch (const Error& e) {
      log_ << "bench: skipping " << s << " for motion blur: " << e.what() << "\n";
      continue;
    }
    for (unsigned th : o_.threads) {
      progress(name, s, "motion-blur build, " + std::to_string(th) + " thread(s)");
      Figure& f = figure("mblur_build_ms", name, s, "ms", th);
      repeat(f, [&] { const Timer t; a->build_motion(open, close, config(th)); return t.ms(); });
    }
    a->build_motion(open, close, config());
    built.emplace_back(s, std::move(a));
    ++steps_;
  }
  // A scene with instances (the robots) also through bvh8's two levels,
  // which turn the instances on their arcs (what render --shutter traces).
  if (scene.instancing && !scene.instancing->soupless &&
      std::find(structures_.begin(), structures_.end(), "bvh8") != structures_.end()) {
    std::unique_ptr<Accel> made = make_scene_accel(scene, "bvh8");
    std::unique_ptr<MotionAccel> a(dynamic_cast<MotionAccel*>(made.get()));
    if (a) {
      (void)made.release();
      for (unsigned th : o_.threads) {
        progress(name, kTwoLevels, "motion-blur build, " + std::to_string(th) + " thread(s)");
        // A fresh structure each time: every mesh built (a frame of an
        // animation keeps its static meshes and builds the top level alone).
        Figure& f = figure("mblur_build_ms", name, kTwoLevels, "ms", th);
        repeat(f, [&] {
          const Timer t;
          const std::unique_ptr<Accel> fresh = make_scene_accel(scene, "bvh8");
          dynamic_cast<MotionAccel&>(*fresh).build_motion(open, close, config(th));
          return t.ms();
        });
      }
      a->build_motion(open, close, config());
      built.emplace_back(kTwoLevels, std::move(a));
    }
  }
  const std::pair<const char*, const TimedSet*> kinds[] = {
      {"mblur_primary_mrays", &primary}, {"mblur_shadow_mrays", &shadow}, {"mblur_diffuse_mrays", &diffuse}};
  for (unsigned th : o_.threads) {
    progress(name, "every structure", "motion-blur rays, " + std::to_string(th) + " thread(s), in turns");
    for (const auto& [exp, set] : kinds) {
      if (set->rays.empty()) continue;
      const bool any = set == &shadow;
      std::vector<Figure*> figs;
      figs.reserve(built.size());
      for (const auto& b : built) figs.push_back(&figure(exp, name, b.first, "Mrays/s", th));
      for (const auto& b : built) (void)motion_rate(*b.second, *set, any, th);  // warm-up
      for (unsigned r = 0; r < o_.reps; ++r)
        for (std::size_t k = 0; k < built.size(); ++k) figs[k]->reps.push_back(motion_rate(*built[k].second, *set, any, th));
    }
  }
  // One blurred frame (build the motion blur, render spp samples at their
  // times) against its spp sub-frames one by one (each: the mesh lerped to
  // the stratum's middle, a refit, a render of one sample), raycast.
  constexpr unsigned kSubframes = 8;
  const auto integrator = make_integrator("raycast");
  for (unsigned th : o_.threads) {
    progress(name, "bvh8", "a blurred frame against " + std::to_string(kSubframes) + " sub-frames, " + std::to_string(th) + " thread(s)");
    RenderSettings rs = settings(th);
    Figure& blurred = figure("mblur_frame_ms", name, "bvh8", "ms", th, "spp " + std::to_string(kSubframes));
    auto mb = make_motion_accel("bvh8");
    repeat(blurred, [&] {
      const Timer t;
      mb->build_motion(open, close, config(th));
      RenderContext c(*mb, scene, open, shutter.open_camera());
      c.set_motion(*mb, close, shutter.close_camera());
      RenderSettings s = rs;
      s.spp = kSubframes;
      (void)render(c, *integrator, s, false);
      return t.ms();
    });
    Figure& subframes = figure("mblur_subframes_ms", name, "bvh8", "ms", th, std::to_string(kSubframes) + " sub-frames");
    auto sharp = make_accel("bvh8");
    std::vector<Vec3> pos(open.positions.size());
    repeat(subframes, [&] {
      const Timer t;
      for (unsigned k = 0; k < kSubframes; ++k) {
        const float time = (static_cast<float>(k) + 0.5f) / kSubframes;
        for (std::size_t i = 0; i < pos.size(); ++i) pos[i] = lerp_point(open.positions[i], close.positions[i], time);
        SceneView at = open;
        at.positions = pos;
        if (k == 0) sharp->build(at, config(th));
        else sharp->refit(at);
        (void)render(RenderContext(*sharp, scene, at, lerp_camera(shutter.open_camera(), shutter.close_camera(), time)),
                     *integrator, rs, false);
      }
      return t.ms();
    });
  }
}

void Bench::motion_tables(std::ostream& md) const {
  md << " rays at uniform random times in the shutter of each scene's middle frame (open for the whole frame interval), "
        "from the motion-blur bvh8's hits; each structure's own motion blur (Embree: two time steps). bvh8-2l: a scene of "
        "instances through bvh8's two levels (instances slerped on their arcs, as render --shutter traces them; the others "
        "lerp the soup).\n";
  const char* const kinds[][2] = {{"mblur_primary_mrays", "primary"}, {"mblur_shadow_mrays", "shadow"}, {"mblur_diffuse_mrays", "diffuse"},
                                  {"mblur_build_ms", "build ms"}};
  std::vector<std::string> cols;
  for (const Figure& f : figures_)
    if (f.experiment == "mblur_primary_mrays" && std::find(cols.begin(), cols.end(), f.structure) == cols.end()) cols.push_back(f.structure);
  for (const auto& [exp, title] : kinds)
    for (unsigned th : o_.threads) {
      md << "\n### Motion blur, " << title << (std::string(exp).ends_with("mrays") ? " Mrays/s" : "") << ", " << th << " thread(s)\n\n| scene | ";
      for (const auto& s : cols) md << s << " | ";
      md << "\n|---|";
      for (std::size_t i = 0; i < cols.size(); ++i) md << "---|";
      md << "\n";
      for (const auto& scene : scenes_done_) {
        md << "| " << scene << " (" << triangles_.at(scene) << " tris) | ";
        for (const auto& s : cols) md << cell(find(exp, scene, s, th)) << " | ";
        md << "\n";
      }
    }
  md << "\n### A blurred frame (bvh8, 8 samples at their times) against its 8 sub-frames rendered one by one (lerp, refit, render)\n\n"
     << "| scene | threads | blurred frame ms | 8 sub-frames ms | sub-frames / blurred |\n|---|---|---|---|---|\n";
  for (const auto& scene : scenes_done_)
    for (unsigned th : o_.threads) {
      const Figure* b = find("mblur_frame_ms", scene, "bvh8", th, "spp 8");
      const Figure* s = find("mblur_subframes_ms", scene, "bvh8", th, "8 sub-frames");
      if (!b || !s) continue;
      md << "| " << scene << " | " << th << " | " << cell(b) << " | " << cell(s) << " | " << num(s->median() / b->median()) << "x |\n";
    }
}

}  // namespace atracer::bench_detail
