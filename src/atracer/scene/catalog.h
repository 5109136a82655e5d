#pragma once
/// \file The scene catalog: maps a name (`-scn NAME`) to files or a generator,
/// a camera, a light and a frame range. Format: JSON, documented in README.md
/// ("Scene catalog"); the default catalog is scenes/catalog.json, compiled in.
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "atracer/scene/scene.h"

namespace atracer {

/// A zero-based, inclusive frame range: "7:7" is the eighth frame alone.
struct FrameRange {
  std::size_t first = 0, last = 0;
  /// Parses "A:B" (or "A" for one frame); throws Error on anything else or A > B.
  static FrameRange parse(const std::string& text);
};

/// One catalog entry, as written in the catalog file.
struct SceneSpec {
  std::string name;
  std::string description;
  std::string generator;                  ///< "marbles", "random" or "forest"; empty when `path` is set.
  std::map<std::string, double> params;   ///< Generator parameters (numbers).
  std::map<std::string, std::string> text_params;  ///< Generator parameters that are text (forest's "mesh").
  std::string path;                       ///< File, directory, glob or printf pattern, relative to the scene root.
  std::optional<FrameRange> frames;       ///< Subset of the frames the path or generator yields.
  std::optional<Camera> camera;
  std::optional<PointLight> light;
  std::optional<Vec3> sky;                ///< Sky radiance for the path tracer.
  std::vector<AreaLight> area_lights;
  std::string animation;                  ///< "", "explode", "rigid" or "deform": a procedural animation of the mesh.
  unsigned animation_frames = 16;
  std::uint64_t animation_seed = 1;
  std::optional<bool> smooth;             ///< "smooth": true as --smooth, false as --flat.
  std::optional<unsigned> tessellation;   ///< "tessellation": AFF spheres and cones (AffOptions).
  std::optional<unsigned> fps;            ///< "fps": frames per second of a glTF animation.
  std::optional<std::string> gltf_animation;  ///< "gltf_animation": the glTF animations that play (all, an index or a name).
  std::optional<std::string> gltf_camera;     ///< "gltf_camera": the glTF camera (an index or a name).
  std::optional<bool> flatten;            ///< "flatten": true as --flatten.
};

/// How scenes load where the file does not say; unset: the catalog's value, else the default.
struct LoadOptions {
  std::optional<unsigned> tessellation;   ///< --tessellation: segments around AFF spheres and cones (default 16).
  std::optional<unsigned> fps;            ///< --fps: frames per second of a glTF animation (default 30).
  std::optional<std::string> gltf_animation;  ///< --animation: the glTF animations that play (default all).
  std::optional<std::string> gltf_camera;     ///< --camera: the glTF camera (default the first in node order).
  /// true (--smooth): smooth-shade, recomputing normals where the scene has none
  /// (Scene::smooth); false (--flat): facet normals only, the file's ignored;
  /// unset: the file's normals where it has them, flat elsewhere.
  std::optional<bool> smooth;
  /// true (--flatten): the scene as one soup, its instances forgotten (so it
  /// is traced as before two-level scenes); unset or false: two levels where
  /// the scene has instances (Scene::instancing).
  std::optional<bool> flatten;
  /// true (--stream-frames): an OBJ or PLY sequence's frames read as the
  /// animation reaches them, the next while the current renders (each must
  /// have frame 0's topology); unset or false: stored at load where they fit
  /// in memory together, streamed where they do not (FrameLoading::automatic).
  std::optional<bool> stream_frames;
};

class Catalog {
 public:
  /// Parses catalog JSON; `source` names it in errors. Unknown keys are errors.
  static Catalog parse(const std::string& json_text, const std::string& source);
  static Catalog load(const std::string& path);
  /// The catalog compiled into the program (scenes/catalog.json).
  static const Catalog& builtin();

  std::vector<std::string> names() const;
  const SceneSpec* find(const std::string& name) const;
  /// Loads scene `name`; paths resolve against scene_root. Throws Error for an unknown name.
  Scene load(const std::string& name, const std::string& scene_root, const LoadOptions& options = {}) const;

 private:
  std::map<std::string, SceneSpec> specs_;
};

class Catalog;
/// Loads a scene from a spec (generator or path); a name the spec refers to
/// (forest's "mesh") is looked up in `catalog` (null: the built-in one).
Scene load_scene_spec(const SceneSpec& spec, const std::string& scene_root, const LoadOptions& options = {},
                      const Catalog* catalog = nullptr);
/// Loads a file, directory, glob or pattern by its extension (.obj; .ply for a pattern or glob of PLY files).
Scene load_scene_path(const std::string& spec, const LoadOptions& options = {});
/// A built-in catalog scene by name when there is one and no file of that
/// name, else load_scene_path(); with a camera and a light (the library API
/// and the Python module). scene_root empty: default_scene_root().
Scene load_named_or_path(const std::string& name_or_path, const std::string& scene_root = "", const LoadOptions& options = {});
/// Applies LoadOptions::smooth to a loaded scene (--smooth, --flat).
void apply_shading(Scene& scene, const LoadOptions& options);
/// The scene root: $ATRACER_SCENE_ROOT, else ../shared/scenes from the working
/// directory, else ../shared/scenes beside the source tree.
std::string default_scene_root();
/// Restricts a scene to frames [range.first, range.last].
Scene select_frames(Scene scene, const FrameRange& range);

}  // namespace atracer
