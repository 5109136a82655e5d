#pragma once
/// \file What `atracer render` and `atracer info` do, callable from tests.
#include <atomic>
#include <iosfwd>

#include "atracer/app/options.h"
#include "atracer/scene/scene_request.h"

namespace atracer {

/// Loads the scene the options name (catalog entry or path), restricted to --frames.
/// The scene-loading request the options make (scene/scene_request.h).
SceneRequest scene_request(const Options& options);
/// load_scene(scene_request(options)).
Scene load_scene_for(const Options& options);

/// Throws UsageError when an output (-statsFile, --hits) is one of the inputs
/// (--scene, --catalog, --rays) or a frame file of --out: it would be overwritten.
void check_outputs_are_not_inputs(const Options& options);

/// Renders the animation: per frame, build (every rebuild_every frames) or
/// refit, render, write stats and the PNG. With options.loop, starts over at
/// the end until `stop` is set. Progress goes to `log`. Returns frames rendered.
std::size_t run_render(const Options& options, std::ostream& log, const std::atomic<bool>* stop = nullptr);

/// Prints the scene and the built structure.
void run_info(const Options& options, std::ostream& out);

}  // namespace atracer
