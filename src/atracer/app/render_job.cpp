#include "atracer/app/render_job.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <ostream>

#include "atracer/accel/two_level/instanced_accel.h"
#include "atracer/app/render_farm.h"
#include "atracer/scene/instancing.h"
#include "atracer/scene/procedural.h"
#include "atracer/util/file_io.h"
#include "atracer/util/parse.h"
#include "atracer/util/timer.h"

namespace fs = std::filesystem;

namespace atracer {

SceneRequest scene_request(const Options& o) {
  SceneRequest r;
  r.name = o.scene_path.empty() ? o.scene_name : "";
  r.path = o.scene_path;
  r.catalog_path = o.catalog_path;
  r.scene_root = o.scene_root;
  r.load = o.load;
  if (!o.animate.empty()) r.animate = AnimationRequest{o.animate, o.animate_frames, o.animate_seed};
  r.frames = o.frames;
  r.keep_next_frame = o.shutter.on() && (o.command == "render" || o.command == "query");
  return r;
}

Scene load_scene_for(const Options& o) { return load_scene(scene_request(o)); }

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

std::size_t run_render(const Options& o, std::ostream& log, const std::atomic<bool>* stop) {
  return run_render_job(o, log, stop).rendered;
}

void run_info(const Options& o, std::ostream& out) {
  const Scene scene = load_scene_for(o);
  for (const auto& w : scene.warnings) out << "warning: " << printable(w) << "\n";
  const FrameData frame(scene, 0);
  const BBox b = frame.view().bounds();
  const bool soupless = scene.instancing && scene.instancing->soupless;
  std::size_t vertices = scene.vertex_count;
  std::size_t smooth_meshes = 0;
  if (soupless)
    for (const Scene& m : scene.instancing->meshes) {
      vertices += m.vertex_count;
      smooth_meshes += !m.normal_indices.empty() || m.smooth;
    }
  out << "scene " << scene.name << "\n  triangles " << scene.world_triangle_count() << "\n  vertices " << vertices
      << (soupless ? " (the meshes'; no soup is stored)" : "") << "\n  frames " << scene.frame_count() << "\n  materials " << scene.materials.size() << "\n  bounds ["
      << b.lo.x << " " << b.lo.y << " " << b.lo.z << "] - [" << b.hi.x << " " << b.hi.y << " " << b.hi.z << "]\n"
      << "  shading " << (soupless ? "the meshes' (" + std::to_string(smooth_meshes) + " of " + std::to_string(scene.instancing->meshes.size()) + " smooth)"
                          : !scene.normal_indices.empty() ? "smooth (the file's vertex normals)"
                          : scene.smooth                ? "smooth (normals recomputed every frame)"
                                                        : "flat")
      << "\n  triangle test " << (o.build.watertight ? "watertight (Woop, Benthin, Wald)" : "Moeller-Trumbore") << "\n";
  for (const std::string& line : scene.about) out << "  " << printable(line) << "\n";
  if (scene.instancing) {
    const Instancing& inst = *scene.instancing;
    out << "  meshes " << inst.meshes.size() << " (" << inst.unique_triangles() << " unique triangles)\n  instances "
        << inst.instances.size() << " (" << inst.instanced_triangles() << " instanced triangles)\n";
  } else {
    out << "  meshes 1 (one soup" << (o.load.flatten.value_or(false) ? ", --flatten" : "") << ")\n  instances 1\n";
  }
  auto accel = make_scene_accel(scene, o.structure);
  const Timer t;
  build_structure(*accel, frame.view(), o.build);
  const double ms = t.ms();
  check_interrupt(scene.name);
  const MemoryStats m = accel->memory();
  out << "structure " << accel->describe() << "\n  build " << ms << " ms\n  memory " << m.node_bytes << " B nodes + "
      << m.ref_bytes << " B references + " << m.triangle_bytes << " B triangle copies\n";
}

}  // namespace atracer
