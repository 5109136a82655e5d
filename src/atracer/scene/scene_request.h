#pragma once
/// \file One scene-loading request for every front end: the command line
/// (-scn, --scene, --catalog, --scene-root, --animate, --frames, --smooth,
/// --flat, --tessellation), the C++ API (load_mesh) and Python
/// (load_scene, Animation) all load through load_scene(SceneRequest).
#include <cstdint>
#include <optional>
#include <string>

#include "atracer/scene/catalog.h"

namespace atracer {

/// --animate KIND[:N[:SEED]]: a procedural animation of the scene's first frame.
struct AnimationRequest {
  std::string kind;       ///< "explode", "rigid" or "deform".
  unsigned frames = 16;   ///< 1..100000
  std::uint64_t seed = 1;
  /// Parses KIND[:N[:SEED]]; throws Error("WHAT: ...") naming what is wrong.
  static AnimationRequest parse(const std::string& spec, const std::string& what = "animate");
};

struct SceneRequest {
  std::string name;          ///< A catalog scene (-scn), or
  std::string path;          ///< a scene file, folder, glob or frame pattern (--scene); exactly one of the two.
  std::string catalog_path;  ///< --catalog; empty: the built-in catalog.
  std::string scene_root;    ///< --scene-root; empty: default_scene_root().
  LoadOptions load;          ///< --tessellation, --smooth / --flat.
  std::optional<AnimationRequest> animate;  ///< --animate.
  std::optional<FrameRange> frames;         ///< --frames A:B (after the animation).
  /// --frames with --shutter: the frame after B too, where the scene has it
  /// (Scene::trailing_frames): the last frame's shutter closes in it.
  bool keep_next_frame = false;

  /// A request as load_mesh and Python take a scene: a catalog name when the
  /// catalog has one and no file of that name exists, else a path.
  static SceneRequest named_or_path(const std::string& name_or_path, const std::string& scene_root = "");
};

/// Loads what `r` asks for, with a camera and a light (the automatic ones
/// where the scene has none). Throws Error.
Scene load_scene(const SceneRequest& r);

}  // namespace atracer
