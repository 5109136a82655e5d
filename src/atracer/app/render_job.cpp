#include "atracer/app/render_job.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <ostream>

#include "atracer/app/stats_writer.h"
#include "atracer/scene/procedural.h"
#include "atracer/util/file_io.h"
#include "atracer/util/parse.h"
#include "atracer/util/timer.h"

namespace fs = std::filesystem;

namespace atracer {

Scene load_scene_for(const Options& o) {
  const std::string root = o.scene_root.empty() ? default_scene_root() : o.scene_root;
  Scene scene;
  if (!o.scene_path.empty()) {
    scene = load_scene_path(o.scene_path, o.load);
    ensure_camera_and_light(scene);
  } else {
    const Catalog catalog = o.catalog_path.empty() ? Catalog::builtin() : Catalog::load(o.catalog_path);
    scene = catalog.load(o.scene_name, root, o.load);
  }
  if (!o.animate.empty()) {
    scene = make_animation(select_frames(std::move(scene), FrameRange{0, 0}), o.animate, o.animate_frames, o.animate_seed);
    ensure_camera_and_light(scene);
  }
  if (o.frames) scene = select_frames(std::move(scene), *o.frames);
  return scene;
}

void check_outputs_are_not_inputs(const Options& o) {
  const std::pair<const std::string*, const char*> outputs[] = {
      {&o.stats_file, "-statsFile"}, {&o.hits_file, "--hits"}, {&o.output_file, "-o"}};
  const std::pair<const std::string*, const char*> inputs[] = {{&o.scene_path, "--scene"},
                                                                {&o.catalog_path, "--catalog"},
                                                                {&o.rays_file, "--rays"},
                                                                {&o.structure_file, "--structure-file"}};
  for (const auto& [out, out_flag] : outputs) {
    if (out->empty() || *out == "-") continue;
    for (const auto& [in, in_flag] : inputs)
      if (!in->empty() && same_file(*out, *in))
        throw UsageError(std::string(out_flag) + " " + *out + " is the " + in_flag + " input: it would be overwritten");
  }
  if (o.save && !o.stats_file.empty()) {
    const fs::path s(o.stats_file);
    const std::string name = s.filename().string();
    const bool frame_name = name.rfind("frame_", 0) == 0 && (s.extension() == ".png" || s.extension() == ".exr");
    if (frame_name && same_file(s.has_parent_path() ? s.parent_path().string() : ".", o.out_dir))
      throw UsageError("-statsFile " + o.stats_file + " is a frame file of --out " + o.out_dir + ": a frame would overwrite it");
  }
  if (o.stats_file == o.hits_file && !o.stats_file.empty())
    throw UsageError("-statsFile and --hits are the same file");
}

namespace {
std::string frame_file(const std::string& dir, std::size_t frame) {
  char name[32];
  std::snprintf(name, sizeof name, "frame_%05zu.png", frame);
  return (fs::path(dir) / name).string();
}
}  // namespace

std::size_t run_render(const Options& o, std::ostream& log, const std::atomic<bool>* stop) {
  check_outputs_are_not_inputs(o);
  o.build.validate();
  o.render.validate();
  const Scene scene = load_scene_for(o);
  for (const auto& w : scene.warnings) log << "warning: " << printable(w) << "\n";
  const std::size_t first_frame = o.frames ? o.frames->first : 0;
  auto accel = make_accel(o.structure);
  auto integrator = make_integrator(o.render_mode, o.integrator);
  if (o.save) {
    std::error_code ec;
    fs::create_directories(o.out_dir, ec);
    if (ec) throw Error(o.out_dir, 0, "cannot create the output folder: " + ec.message());
  }
  std::optional<StatsWriter> stats;
  if (!o.stats_file.empty())
    stats.emplace(o.stats_file, accel->name(), scene.name, o.render.threads, o.render.width, o.render.height);
  if (!o.quiet)
    log << "scene " << scene.name << ": " << scene.triangle_count() << " triangles, " << scene.frame_count()
        << " frames; structure " << accel->name() << "; " << o.render.width << "x" << o.render.height << ", "
        << o.render.threads << " thread(s)\n";

  FrameData frame(scene, 0);
  std::size_t rendered = 0, since_build = 0;
  bool built = false;
  const Timer total;
  do {
    for (std::size_t f = 0; f < scene.frame_count(); ++f) {
      if (stop && stop->load()) return rendered;
      frame.load(scene, f);
      FrameStats s;
      s.frame = first_frame + f;
      const Timer t;
      if (!built || since_build >= o.rebuild_every || !accel->supports_refit()) {
        build_structure(*accel, frame.view(), o.build);
        built = true;
        since_build = 0;
        s.rebuilt = true;
      } else {
        accel->refit(frame.view());
        s.rebuilt = false;
      }
      ++since_build;
      s.update_ms = t.ms();
      const RenderContext ctx(*accel, scene, frame.view(), scene.camera_at(f));
      RenderSettings rs = o.render;
      rs.seed = s.frame;  // a new random stream per frame, the same for any thread count
      const RenderResult r = render(ctx, *integrator, rs);
      s.render_ms = r.ms;
      s.rays = r.stats.rays;
      s.nodes_visited = r.stats.nodes_visited;
      s.tris_tested = r.stats.tris_tested;
      const MemoryStats mem = accel->memory();
      s.node_bytes = mem.node_bytes;
      s.ref_bytes = mem.ref_bytes;
      s.triangle_bytes = mem.triangle_bytes;
      s.node_count = accel->node_count();
      s.triangles = scene.triangle_count();
      if (o.save) write_png(frame_file(o.out_dir, s.frame), r.image);
      if (o.exr) {
        std::string exr = frame_file(o.out_dir, s.frame);
        exr.replace(exr.size() - 4, 4, ".exr");
        write_exr(exr, o.render.width, o.render.height, r.linear);
      }
      if (stats) stats->write(s);
      ++rendered;
      if (!o.quiet) {
        const double per_frame = total.ms() / static_cast<double>(rendered);
        const double left = o.loop ? 0 : per_frame * static_cast<double>(scene.frame_count() - f - 1) / 1000.0;
        char line[256];
        std::snprintf(line, sizeof line, "frame %zu/%zu (#%zu): %s %.2f ms, render %.2f ms, %.2f Mrays/s%s", f + 1,
                      scene.frame_count(), s.frame, s.rebuilt ? "build" : "refit", s.update_ms, s.render_ms,
                      static_cast<double>(s.rays) / (s.render_ms * 1000.0),
                      o.loop ? "" : (", ~" + std::to_string(std::lround(left)) + " s left").c_str());
        log << line << "\n" << std::flush;
      }
    }
  } while (o.loop && !(stop && stop->load()));
  return rendered;
}

void run_info(const Options& o, std::ostream& out) {
  const Scene scene = load_scene_for(o);
  for (const auto& w : scene.warnings) out << "warning: " << printable(w) << "\n";
  const FrameData frame(scene, 0);
  const BBox b = frame.view().bounds();
  out << "scene " << scene.name << "\n  triangles " << scene.triangle_count() << "\n  vertices " << scene.vertex_count
      << "\n  frames " << scene.frame_count() << "\n  materials " << scene.materials.size() << "\n  bounds ["
      << b.lo.x << " " << b.lo.y << " " << b.lo.z << "] - [" << b.hi.x << " " << b.hi.y << " " << b.hi.z << "]\n"
      << "  shading " << (!scene.normal_indices.empty() ? "smooth (the file's vertex normals)"
                          : scene.smooth                ? "smooth (normals recomputed every frame)"
                                                        : "flat")
      << "\n  triangle test " << (o.build.watertight ? "watertight (Woop, Benthin, Wald)" : "Moeller-Trumbore") << "\n";
  auto accel = make_accel(o.structure);
  const Timer t;
  build_structure(*accel, frame.view(), o.build);
  const double ms = t.ms();
  check_interrupt(scene.name);
  const MemoryStats m = accel->memory();
  out << "structure " << accel->describe() << "\n  build " << ms << " ms\n  memory " << m.node_bytes << " B nodes + "
      << m.ref_bytes << " B references + " << m.triangle_bytes << " B triangle copies\n";
}

}  // namespace atracer
