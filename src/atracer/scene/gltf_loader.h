#pragma once
/// \file glTF 2.0 scenes (issue 45), read through tinygltf (Debian's
/// libtinygltf-dev): `.gltf` (JSON with external buffers or base64 `data:`
/// URIs) and `.glb`. The default scene (else the first) with its node tree;
/// each glTF mesh drawn by rigid nodes is one mesh (its triangle primitives,
/// modes 4, 5 and 6), each node that draws one an instance, placed frame by
/// frame by the animations that play (all at once, as viewers play them,
/// or the one GltfOptions::animation names), frame k at time k / fps. A
/// skinned or morphed node deforms a mesh of its own (gltf_deform.h). The
/// scene stores no soup (Instancing::soupless), and --flatten makes it.
/// Materials give their base colour (factor and texture) and emission
/// (gltf_material.h); the first perspective camera and point light are the
/// scene's (gltf_view.h).
#include <string>

#include "atracer/scene/scene.h"

namespace atracer {

struct GltfOptions {
  double fps = 30;             ///< Frames per second of animation time.
  bool external_files = true;  ///< Whether buffers may name other files (the fuzzer reads none).
  std::string animation = "all";  ///< The animations that play: all, or one's index or name (--animation).
  std::string camera;          ///< The camera: empty the first in node order, else one's index or name (--camera).
};

/// Loads a .gltf or .glb file; throws Error naming the file and the JSON
/// path of what is wrong ("accessors[3].count: ...").
Scene load_gltf(const std::string& path, const GltfOptions& options = {});
/// The same from the file's bytes; `name` names it in errors, external
/// files resolve against `base_dir`.
Scene load_gltf_bytes(const std::string& bytes, const std::string& name, const std::string& base_dir, const GltfOptions& options = {});

}  // namespace atracer
