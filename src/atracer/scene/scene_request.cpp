#include "atracer/scene/scene_request.h"

#include <filesystem>

#include "atracer/scene/instanced_frame.h"
#include "atracer/scene/procedural.h"
#include "atracer/util/parse.h"

namespace fs = std::filesystem;

namespace atracer {

AnimationRequest AnimationRequest::parse(const std::string& spec, const std::string& what) {
  AnimationRequest a;
  const auto c1 = spec.find(':');
  a.kind = spec.substr(0, c1);
  if (a.kind != "explode" && a.kind != "rigid" && a.kind != "deform")
    throw Error(what + ": unknown animation " + quote_token(a.kind) + " (known: explode, rigid, deform)");
  if (c1 != std::string::npos) {
    const auto c2 = spec.find(':', c1 + 1);
    a.frames = parse_number<unsigned>(spec.substr(c1 + 1, c2 == std::string::npos ? std::string::npos : c2 - c1 - 1),
                                      what, 1, 100000);
    if (c2 != std::string::npos)
      a.seed = parse_number<std::uint64_t>(spec.substr(c2 + 1), what, 0, 0xffffffffu);
  }
  return a;
}

SceneRequest SceneRequest::named_or_path(const std::string& name_or_path, const std::string& scene_root) {
  SceneRequest r;
  r.scene_root = scene_root;
  std::error_code ec;
  if (Catalog::builtin().find(name_or_path) && !fs::exists(name_or_path, ec)) r.name = name_or_path;
  else r.path = name_or_path;
  return r;
}

Scene load_scene(const SceneRequest& r) {
  if (r.name.empty() == r.path.empty()) throw Error("a scene request names a catalog scene or a path: exactly one of them");
  const std::string root = r.scene_root.empty() ? default_scene_root() : r.scene_root;
  Scene scene;
  bool flatten = r.load.flatten.value_or(false);
  if (!r.path.empty()) {
    scene = load_scene_path(r.path, r.load);
    ensure_camera_and_light(scene);
  } else {
    const Catalog catalog = r.catalog_path.empty() ? Catalog::builtin() : Catalog::load(r.catalog_path);
    scene = catalog.load(r.name, root, r.load);
    if (const SceneSpec* spec = catalog.find(r.name); spec && !r.load.flatten) flatten = spec->flatten.value_or(false);
  }
  if (r.animate) {
    scene = make_animation(select_frames(std::move(scene), FrameRange{0, 0}), r.animate->kind, r.animate->frames,
                           r.animate->seed);
    ensure_camera_and_light(scene);
  }
  if (r.frames) {
    FrameRange range = *r.frames;
    const bool next = r.keep_next_frame && range.last + 1 < scene.frame_count();
    if (next) ++range.last;
    scene = select_frames(std::move(scene), range);
    scene.trailing_frames = next ? 1 : 0;
  }
  // Last: --animate rigid makes instances of its own, which --flatten drops too.
  if (flatten) flatten_instances(scene);
  return scene;
}

}  // namespace atracer
