#pragma once
/// \file The `atracer` command line: the thesis's flags exactly as written
/// (appendix A: -scn -bn -mlt -th -res -fpb -f -save -statsFile) plus GNU-style
/// long equivalents. Parsing is separate from running so tests can check it.
#include <optional>
#include <string>
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/accel/motion_accel.h"
#include "atracer/anim/shutter.h"
#include "atracer/render/renderer.h"
#include "atracer/scene/catalog.h"
#include "atracer/util/error.h"

namespace atracer {

/// Thrown for a bad command line; the front end prints it with a usage hint and exits 2.
class UsageError : public Error {
 public:
  using Error::Error;
};

struct Options {
  std::string command = "render";       ///< render | info | view | query | build | help | version
  std::string scene_name;               ///< -scn NAME (catalog); default "marbles".
  std::string scene_path;               ///< --scene PATH (file, directory, glob or pattern).
  std::string catalog_path;             ///< --catalog PATH; empty: the built-in catalog.
  std::string scene_root;               ///< --scene-root DIR; empty: default_scene_root().
  std::string structure = "bvh";        ///< --structure NAME
  std::string render_mode = "raycast";  ///< --render MODE
  std::optional<FrameRange> frames;     ///< --frames A:B
  std::string animate;                  ///< --animate KIND[:FRAMES[:SEED]]: explode, rigid or deform.
  LoadOptions load;                     ///< --tessellation N, --smooth
  unsigned animate_frames = 16;
  std::uint64_t animate_seed = 1;
  std::string out_dir = "out";          ///< --out DIR
  std::string stats_file;               ///< -statsFile PATH (.csv, or .json/.jsonl for JSON Lines)
  BuildConfig build;                    ///< -bn, -mlt, --sah-*
  Shutter shutter;                      ///< --shutter S, --shutter-offset O (motion blur; off by default)
  RenderSettings render;                ///< -res, -th, --spp
  IntegratorSettings integrator;        ///< --max-depth, --ao-samples, --ao-distance
  unsigned rebuild_every = 1;           ///< -fpb N: full rebuild every N frames, refit between.
  bool rebuild_auto = false;            ///< -fpb auto: rebuild when the SAH cost grows past the threshold (rebuild_every is 1).
  bool rebuild_rule_cost = true;        ///< -fpb auto weighs measured build and render times (--rebuild-rule threshold: false).
  double rebuild_threshold = 1.3;       ///< --rebuild-threshold X: -fpb auto's factor over the cost after the last build.
  /// --async-rebuild MODE (with -fpb auto): the rebuild a refit asks for runs
  /// on a worker thread while frames go on with the refitted tree.
  bool async_rebuild = false;
  /// 0 (--async-rebuild ready): the new tree replaces the old at the first
  /// frame after it is ready (timing decides which). N > 0: exactly N frames
  /// after the frame that asked for it, waiting for it if need be, so every
  /// run gives the same frames.
  unsigned async_lag = 0;
  bool loop = false;                    ///< -f: render the animation endlessly until interrupted.
  bool save = false;                    ///< -save: a PNG per frame into out_dir.
  bool exr = false;                     ///< --exr: also the linear radiance as frame_NNNNN.exr (with -save).
  bool quiet = false;                   ///< --quiet: no progress lines.
  bool resume = false;                  ///< --resume: skip frames whose files in out_dir are whole (needs -save).
  bool distribute_tiles = false;        ///< --distribute tiles: MPI ranks share each frame's blocks (default: frames).
  unsigned chunk = 0;                   ///< --chunk N: frames per MPI chunk (whole -fpb periods); 0: shrinking chunks.
  bool headless_loop = false;           ///< --headless-loop: -f without a window (render until interrupted).
  std::string view_script;              ///< --view-script "...": drive the viewer (tests, demos).
  std::string rays_file, hits_file;     ///< query: --rays FILE, --hits FILE (default: stdout).
  bool binary_rays = false;             ///< query: --binary (ray and hit files in the binary format).
  bool any_hit = false;                 ///< query: --any (occlusion only).
  std::size_t query_frame = 0;          ///< query and build: --frame N.
  std::string structure_file;           ///< query: --structure-file FILE (load instead of building).
  std::string output_file;              ///< build: -o FILE (the saved structure).
  bool list_scenes = false, list_structures = false;
};

/// Parses argv[1..]; throws UsageError with a one-line message for any bad flag or value.
Options parse_options(const std::vector<std::string>& args);
/// The text of --help.
std::string usage_text();

}  // namespace atracer
