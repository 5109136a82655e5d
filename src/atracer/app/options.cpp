#include "atracer/app/options.h"

#include "atracer/scene/scene_request.h"

#include <charconv>
#include <cmath>
#include <map>

#include "atracer/anim/rebuild_policy.h"
#include "atracer/scene/aff_loader.h"
#include "atracer/scene/scene_request.h"
#include "atracer/util/parse.h"

namespace atracer {
namespace {

unsigned parse_unsigned(const std::string& flag, const std::string& value, unsigned lo, unsigned hi) {
  try {
    return parse_number<unsigned>(value, flag, lo, hi);
  } catch (const Error& e) {
    throw UsageError(e.what());
  }
}

/// A finite number in [lo, hi] (`range` says so in the error).
float parse_float_in(const std::string& flag, const std::string& value, float lo, float hi, const char* range) {
  float v = 0;
  if (try_parse_number(value, v) != ParseStatus::Ok || !(v >= lo && v <= hi))
    throw UsageError(flag + ": expected a number in " + range + ", got " + quote_token(value));
  return v;
}

float parse_positive_float(const std::string& flag, const std::string& value) {
  float v = 0;
  if (try_parse_number(value, v) != ParseStatus::Ok || !(v > 0))
    throw UsageError(flag + ": expected a positive finite number, got " + quote_token(value));
  return v;
}

/// A path-valued flag: an empty path is a mistake (it would silently mean the default).
std::string non_empty_path(const std::string& flag, const std::string& value) {
  if (value.empty()) throw UsageError(flag + ": the path is empty");
  return value;
}

/// Each flag's canonical name; thesis spellings and long forms map to one entry.
const std::map<std::string, std::string>& aliases() {
  static const std::map<std::string, std::string> a = {
      {"-scn", "scn"}, {"--scn", "scn"}, {"--scene-name", "scn"},
      {"-bn", "bins"}, {"--bins", "bins"},
      {"-mlt", "max-leaf"}, {"--max-leaf", "max-leaf"}, {"--split", "split"}, {"--leaf-layout", "leaf-layout"}, {"--quality", "quality"},
      {"-th", "threads"}, {"--threads", "threads"}, {"--build-threads", "build-threads"},
      {"--rebuild-threshold", "rebuild-threshold"}, {"--async-rebuild", "async-rebuild"},
      {"--rebuild-rule", "rebuild-rule"},
      {"-res", "res"}, {"--res", "res"},
      {"-fpb", "rebuild-every"}, {"--rebuild-every", "rebuild-every"},
      {"-f", "loop"}, {"--loop", "loop"},
      {"-save", "save"}, {"--save", "save"},
      {"-statsFile", "stats-file"}, {"--stats-file", "stats-file"},
      {"--scene", "scene"}, {"--structure", "structure"}, {"--frames", "frames"}, {"--out", "out"},
      {"--catalog", "catalog"}, {"--animate", "animate"}, {"--scene-root", "scene-root"}, {"--render", "render"},
      {"--spp", "spp"}, {"--max-depth", "max-depth"}, {"--ao-samples", "ao-samples"}, {"--ao-distance", "ao-distance"},
      {"--sah-traversal-cost", "sah-kt"}, {"--sah-intersect-cost", "sah-ki"},
      {"--list-scenes", "list-scenes"}, {"--list-structures", "list-structures"},
      {"--headless-loop", "headless-loop"}, {"--exr", "exr"},
      {"--rays", "rays"}, {"--hits", "hits"}, {"--binary", "binary"}, {"--any", "any"}, {"--watertight", "watertight"}, {"--smooth", "smooth"}, {"--flat", "flat"}, {"--flatten", "flatten"}, {"--stream-frames", "stream-frames"}, {"--tessellation", "tessellation"}, {"--fps", "fps"}, {"--animation", "animation"}, {"--camera", "camera"}, {"--frame", "frame"}, {"--view-script", "view-script"},
      {"--shutter", "shutter"}, {"--shutter-offset", "shutter-offset"},
      {"--structure-file", "structure-file"}, {"-o", "output"}, {"--output", "output"},
      {"--resume", "resume"}, {"--distribute", "distribute"}, {"--chunk", "chunk"},
      {"--quiet", "quiet"}, {"-q", "quiet"}, {"--help", "help"}, {"-h", "help"}, {"--version", "version"},
  };
  return a;
}

bool is_switch(const std::string& key) {
  return key == "loop" || key == "save" || key == "headless-loop" || key == "exr" || key == "binary" || key == "any" || key == "watertight" || key == "smooth" || key == "flat" || key == "flatten" || key == "stream-frames" || key == "list-scenes" || key == "list-structures" || key == "quiet" ||
         key == "resume" || key == "help" || key == "version";
}

}  // namespace

Options parse_options(const std::vector<std::string>& args) {
  Options o;
  std::map<std::string, std::string> given;  // canonical key -> the spelling used
  std::size_t i = 0;
  if (i < args.size() && (args[i] == "render" || args[i] == "info" || args[i] == "view" || args[i] == "query" || args[i] == "build")) o.command = args[i++];
  for (; i < args.size(); ++i) {
    std::string flag = args[i], inline_value;
    bool has_inline = false;
    if (flag.rfind("--", 0) == 0) {
      if (const auto eq = flag.find('='); eq != std::string::npos) {
        inline_value = flag.substr(eq + 1);
        flag.resize(eq);
        has_inline = true;
      }
    }
    const auto it = aliases().find(flag);
    if (it == aliases().end()) {
      if (flag.empty() || flag[0] != '-') throw UsageError("unexpected argument " + quote_token(flag) + " (see --help)");
      throw UsageError("unknown option " + quote_token(flag) + " (see --help)");
    }
    const std::string& key = it->second;
    given[key] = flag;
    auto value = [&]() -> std::string {
      if (has_inline) return inline_value;
      if (i + 1 >= args.size()) throw UsageError(flag + ": missing value");
      return args[++i];
    };
    if (is_switch(key)) {
      if (has_inline) throw UsageError(flag + " takes no value");
      if (key == "loop") o.loop = true;
      else if (key == "save") o.save = true;
      else if (key == "list-scenes") o.list_scenes = true;
      else if (key == "list-structures") o.list_structures = true;
      else if (key == "quiet") o.quiet = true;
      else if (key == "resume") o.resume = true;
      else if (key == "headless-loop") o.headless_loop = o.loop = true;
      else if (key == "exr") o.exr = true;
      else if (key == "binary") o.binary_rays = true;
      else if (key == "any") o.any_hit = true;
      else if (key == "watertight") o.build.watertight = true;
      else if (key == "smooth") o.load.smooth = true;
      else if (key == "flat") o.load.smooth = false;
      else if (key == "flatten") o.load.flatten = true;
      else if (key == "stream-frames") o.load.stream_frames = true;
      else if (key == "help") o.command = "help";
      else if (key == "version") o.command = "version";
      continue;
    }
    if (key == "res") {
      // -res W H, --res WxH, --res=WxH (W,H also).
      const bool one_value = has_inline || (i + 1 < args.size() && args[i + 1].find_first_of("x,") != std::string::npos);
      if (one_value) {
        const std::string wh = has_inline ? inline_value : args[++i];
        const auto x = wh.find_first_of("x,");
        if (x == std::string::npos) throw UsageError(flag + ": expected W H or WxH, got " + quote_token(wh));
        o.render.width = parse_unsigned(flag, wh.substr(0, x), 1, 16384);
        o.render.height = parse_unsigned(flag, wh.substr(x + 1), 1, 16384);
      } else {
        if (i + 2 >= args.size()) throw UsageError(flag + ": expected two values, W H");
        o.render.width = parse_unsigned(flag, args[i + 1], 1, 16384);
        o.render.height = parse_unsigned(flag, args[i + 2], 1, 16384);
        i += 2;
      }
      continue;
    }
    const std::string v = value();
    if (key == "scn") {
      if (v.empty()) throw UsageError(flag + ": the scene name is empty");
      o.scene_name = v;
    }
    else if (key == "bins") o.build.bins = parse_unsigned(flag, v, 2, 4096);
    else if (key == "tessellation") o.load.tessellation = parse_unsigned(flag, v, kMinTessellation, kMaxTessellation);
    else if (key == "fps") o.load.fps = parse_unsigned(flag, v, 1, 1000);
    else if (key == "animation") {
      if (v.empty()) throw UsageError(flag + ": expected an animation's index or name, or all");
      o.load.gltf_animation = v;
    }
    else if (key == "camera") {
      if (v.empty()) throw UsageError(flag + ": expected a camera's index or name");
      o.load.gltf_camera = v;
    }
    else if (key == "max-leaf") o.build.max_leaf = parse_unsigned(flag, v, 1, 1024);
    else if (key == "split") {
      if (!parse_four_way_split(v, o.build.split))
        throw UsageError(flag + ": expected " + kFourWaySplitNames + ", got " + quote_token(v));
    }
    else if (key == "quality") {
      if (!parse_build_quality(v, o.build.quality)) throw UsageError(flag + ": expected medium, high or auto, got " + quote_token(v));
    }
    else if (key == "leaf-layout") {
      if (!parse_leaf_layout(v, o.build.leaf_layout)) throw UsageError(flag + ": expected copy or index, got " + quote_token(v));
    }
    else if (key == "threads") o.render.threads = parse_unsigned(flag, v, 1, 1024);
    else if (key == "build-threads") o.build.threads = parse_unsigned(flag, v, 1, 1024);
    else if (key == "rebuild-every") {
      o.rebuild_auto = v == "auto";
      o.rebuild_every = o.rebuild_auto ? 1 : parse_unsigned(flag, v, 1, 1u << 30);
    }
    else if (key == "rebuild-threshold") {
      const float x = parse_positive_float(flag, v);
      if (!(x >= 1.0f)) throw UsageError(flag + ": the threshold is a factor of at least 1 (got " + v + ")");
      o.rebuild_threshold = x;
    }
    else if (key == "rebuild-rule") {
      const auto rule = RebuildPolicy::automatic_rule(v);
      if (!rule) throw UsageError(flag + ": expected threshold or cost, got " + quote_token(v));
      o.rebuild_rule_cost = *rule == RebuildPolicy::Rule::cost;
    }
    else if (key == "async-rebuild") {
      o.async_rebuild = true;
      o.async_lag = v == "ready" ? 0 : parse_unsigned(flag, v, 1, 1u << 20);
    }
    else if (key == "stats-file") o.stats_file = non_empty_path(flag, v);
    else if (key == "scene") o.scene_path = non_empty_path(flag, v);
    else if (key == "structure") {
      try { make_accel(v); } catch (const Error& e) { throw UsageError(flag + ": " + e.what()); }
      o.structure = v;
    }
    else if (key == "frames") {
      try { o.frames = FrameRange::parse(v); } catch (const Error& e) { throw UsageError(std::string(flag) + ": " + e.what()); }
    }
    else if (key == "out") o.out_dir = non_empty_path(flag, v);
    else if (key == "view-script") o.view_script = v;
    else if (key == "rays") o.rays_file = non_empty_path(flag, v);
    else if (key == "hits") o.hits_file = non_empty_path(flag, v);
    else if (key == "structure-file") o.structure_file = non_empty_path(flag, v);
    else if (key == "output") o.output_file = non_empty_path(flag, v);
    else if (key == "distribute") {
      if (v != "frames" && v != "tiles") throw UsageError(flag + ": expected frames or tiles, got " + quote_token(v));
      o.distribute_tiles = v == "tiles";
    }
    else if (key == "chunk") o.chunk = parse_unsigned(flag, v, 1, 1u << 30);
    else if (key == "frame") o.query_frame = parse_unsigned(flag, v, 0, 1u << 30);
    else if (key == "animate") {
      AnimationRequest a;
      try { a = AnimationRequest::parse(v, flag); } catch (const Error& e) { throw UsageError(e.what()); }
      o.animate = a.kind;
      o.animate_frames = a.frames;
      o.animate_seed = a.seed;
    }
    else if (key == "catalog") o.catalog_path = non_empty_path(flag, v);
    else if (key == "scene-root") o.scene_root = non_empty_path(flag, v);
    else if (key == "render") {
      try { make_integrator(v); } catch (const Error& e) { throw UsageError(flag + ": " + e.what()); }
      o.render_mode = v;
    }
    else if (key == "spp") o.render.spp = parse_unsigned(flag, v, 1, 1u << 20);
    else if (key == "max-depth") o.integrator.max_depth = parse_unsigned(flag, v, 0, 1000);
    else if (key == "ao-samples") o.integrator.ao_samples = parse_unsigned(flag, v, 1, 1u << 16);
    else if (key == "ao-distance") o.integrator.ao_distance = parse_positive_float(flag, v);
    else if (key == "shutter") o.shutter.length = parse_float_in(flag, v, 0, 1, "[0, 1]");
    else if (key == "shutter-offset") o.shutter.offset = parse_float_in(flag, v, -1, 1, "[-1, 1]");
    else if (key == "sah-kt") o.build.cost_traversal = parse_positive_float(flag, v);
    else if (key == "sah-ki") o.build.cost_intersect = parse_positive_float(flag, v);
  }
  if (!given.count("build-threads")) o.build.threads = o.render.threads;  // builds follow -th unless told otherwise
  if (given.count("rebuild-threshold") && !o.rebuild_auto)
    throw UsageError(given["rebuild-threshold"] + " sets when -fpb auto rebuilds: use it with -fpb auto");
  // A threshold on its own asks for the rule it belongs to.
  if (given.count("rebuild-threshold") && !given.count("rebuild-rule")) o.rebuild_rule_cost = false;
  if (given.count("rebuild-rule") && !o.rebuild_auto)
    throw UsageError(given["rebuild-rule"] + " chooses how -fpb auto decides: use it with -fpb auto");
  if (o.async_rebuild && !o.rebuild_auto)
    throw UsageError(given["async-rebuild"] + " moves -fpb auto's rebuilds to a worker thread: use it with -fpb auto");
  if (given.count("shutter-offset") && !o.shutter.on())
    throw UsageError(given["shutter-offset"] + " places the shutter: use it with --shutter S (S > 0)");
  if (o.shutter.on()) {
    // The motion-blur structures: bvh8 unless --structure names another that has one.
    if (!given.count("structure")) o.structure = "bvh8";
    try { (void)make_motion_accel(o.structure); } catch (const Error& e) { throw UsageError(given.count("structure") ? given["structure"] + ": " + e.what() : e.what()); }
    if (o.async_rebuild) throw UsageError("--shutter cannot be combined with " + given["async-rebuild"]);
    if (o.command == "build" || o.command == "info" || o.command == "view" || (o.loop && !o.headless_loop))
      throw UsageError("--shutter belongs to 'atracer render' and 'atracer query' (" +
                       (o.command == "render" ? std::string("the viewer") : o.command) + " shows one instant)");
    // --frames keeps the frame after the range (Scene::trailing_frames): a
    // shutter that opens before its frame or closes past the next would need more.
    if (o.frames && (o.shutter.offset < 0 || o.shutter.offset + o.shutter.length > 1))
      throw UsageError("--frames with --shutter needs the shutter within each frame's interval (--shutter-offset O >= 0 and "
                       "O + S <= 1): its frames would need frames outside the range");
  }
  if (given.count("smooth") && given.count("flat"))
    throw UsageError(given["smooth"] + " and " + given["flat"] + " contradict each other: give one");
  if (!o.scene_name.empty() && !o.scene_path.empty()) throw UsageError("give -scn NAME or --scene PATH, not both");
  if (o.scene_name.empty() && o.scene_path.empty()) o.scene_name = "marbles";
  o.render.tonemap = default_tonemap(o.render_mode);
  if (o.exr && !o.save) throw UsageError("--exr writes frames only with -save");
  if (o.resume && !o.save) throw UsageError(given["resume"] + " skips the frames already in --out: it needs -save");
  if (o.resume && o.loop) throw UsageError(given["resume"] + " does not go with an endless loop (-f, --headless-loop)");
  if (o.chunk && o.distribute_tiles) throw UsageError(given["chunk"] + " sizes chunks of frames: it does not apply with --distribute tiles");
  if (o.command != "render")
    for (const char* k : {"resume", "distribute", "chunk"})
      if (given.count(k)) throw UsageError(given[k] + " belongs to 'atracer render'");
  // A flag that does nothing in the chosen command is a mistake, not something to ignore.
  if (!o.view_script.empty() && o.command != "view" && !(o.loop && !o.headless_loop))
    throw UsageError(given["view-script"] + " drives the viewer: use it with 'atracer view' or -f");
  if (o.command == "query")
    for (const char* k : {"save", "out", "stats-file", "render", "spp", "max-depth", "ao-samples", "ao-distance", "exr", "loop",
                          "headless-loop", "res", "rebuild-every"})
      if (given.count(k)) throw UsageError("query: " + given[k] + " does not apply (query traces the rays of --rays)");
  if (o.command == "build") {
    for (const char* k : {"save", "out", "stats-file", "render", "spp", "max-depth", "ao-samples", "ao-distance", "exr", "loop",
                          "headless-loop", "res", "rebuild-every", "rays", "hits", "binary", "any", "structure-file"})
      if (given.count(k)) throw UsageError("build: " + given[k] + " does not apply (build writes one structure to -o FILE)");
    if (o.output_file.empty()) throw UsageError("build needs -o FILE (where to write the structure)");
  } else if (given.count("output")) {
    throw UsageError(given["output"] + " belongs to 'atracer build'");
  }
  if (given.count("frame") && given.count("frames"))
    throw UsageError(given["frame"] + " and " + given["frames"] + " both pick frames: give one");
  if (o.command != "query" && given.count("structure-file")) throw UsageError(given["structure-file"] + " belongs to 'atracer query'");
  if (!o.structure_file.empty())
    for (const char* k : {"bins", "max-leaf", "sah-kt", "sah-ki", "watertight", "structure"})
      if (given.count(k))
        throw UsageError("query: " + given[k] + " does not apply with --structure-file (the file holds the structure and its build settings)");
  if (o.command != "query" && o.command != "build")
    for (const char* k : {"rays", "hits", "binary", "any", "frame"})
      if (given.count(k)) throw UsageError(given[k] + " belongs to 'atracer query'");
  return o;
}

std::string usage_text() {
  return R"(atracer: ray tracing of animated triangle scenes with the structures of
"Data structures for ray tracing" (2009): BVH, SBVH, BIH, SBIH, SBIH2, kd-tree.

usage: atracer [render|info|view|query|build] [options]
       atracer bench [--quick] [options]      (atracer bench --help)
       atracer report BENCH.json [-o REPORT.html]

  render (default)  build or refit a structure per frame and render each frame
  info              load the scene, build the structure once and describe both
  query             read rays (--rays FILE [--binary]) and write one hit per ray
                    (--hits FILE, default stdout): "t prim u v" or "miss"; --any: 1/0;
                    --frame N picks the frame; formats: README "atracer query";
                    --structure-file FILE loads a saved structure instead of building
  build             build the structure for one frame (--frame N, default 0) and save it:
                    -o FILE (a versioned binary file; see README "Saved structures";
                    -o - writes it to standard output)
  view              the interactive viewer (same as -f): an SDL2 window playing the
                    animation in a loop; keys: Space pause, Right/Left step, Tab next
                    structure, M next render mode, arrows/A/D orbit, W/S or +/- zoom, Q quit

scene
  -scn NAME, --scn NAME        scene from the catalog (default: marbles)
  --scene PATH                 .obj (file, directory, glob or printf pattern frame_%02d.obj),
                               .ply, or .aff (BART)
  --catalog PATH               catalog JSON file (default: built in, scenes/catalog.json)
  --scene-root DIR             root for catalog paths (default: $ATRACER_SCENE_ROOT,
                               else ../shared/scenes)
  --frames A:B                 zero-based inclusive frame range (7:7 = the eighth frame)
  --animate KIND[:N[:SEED]]    animate frame 0 procedurally: explode (every triangle flies off),
                               rigid (a few parts move rigidly), deform (twist and wave);
                               N frames (default 16), SEED (default 1)
  --tessellation N             segments around each AFF sphere (s) and cone (c); spheres get
                               N/2 rings (default 16; catalog key "tessellation")
  --fps N                      frames per second of a glTF file's animation, 1 to 1000: frame k
                               is at k / N s (default 30; catalog key "fps")
  --animation N|NAME|all       the glTF animations that play (default all at once; catalog key
                               "gltf_animation")
  --camera N|NAME              the glTF camera (an index into its cameras, or a camera's or
                               node's name; default the first in node order; catalog "gltf_camera")
  --smooth                     smooth shading everywhere: the file's vertex normals, else
                               normals recomputed from every frame (catalog "smooth": true)
  --flat                       flat shading: facet normals only, the file's vertex normals
                               ignored (catalog "smooth": false; default: the file's normals
                               where it has them, flat elsewhere)
  --flatten                    trace the scene as one triangle soup (catalog "flatten": true;
                               default: where the scene knows its objects, the marbles, two
                               levels: a structure per mesh, of --structure's kind, and an
                               8-wide top level over the instances, rebuilt every frame)
  --stream-frames              an OBJ or PLY sequence's frames read as the animation reaches
                               them, the next one while the current one renders (each must have
                               the first frame's topology; default: all read at load where they
                               fit in memory together, streamed where they do not)
  --list-scenes                list the catalog's scenes and exit

structure
  --structure NAME             bvh, sbvh (qbvh), bvh8, bih, sbih, sbih2, sbih2x8, sbih2x16, kdtree,
                               embree, embree-low, embree-high, brute (default: bvh; see
                               --list-structures)
  -bn N, --bins N              binned-SAH bins per axis (default 8)
  -mlt N, --max-leaf N         max triangles per leaf (default 16)
  --split RULE                 sbih/sbih2's three planes per node (sbih2x8/x16: 7 and 15):
                               thesis (the best SAH split, then each side's), optimal (the best
                               three planes of the same cost), interval (the best three by the
                               regions an interval node's children really bound), visit
                               (interval, plus a visit cost per child), wide (visit, and the
                               references wider than half the node as a group of their own),
                               binary (a binary SAH tree's top two levels where they share an axis)
                               (default wide)
  --quality medium|high|auto   how bvh, bvh8 and sbvh build: binned SAH over object splits (medium),
                               or the split BVH with spatial splits (high: static meshes); auto (the
                               default): high for a two-level scene's static meshes, built once,
                               medium for all that is rebuilt or refitted each frame
  --leaf-layout copy|index     leaf triangles as SIMD copies (default) or as ids into the frame's
                               vertices (bih, kdtree, sbih, sbih2, sbih2x8, sbih2x16; less memory,
                               slower leaf tests, a refit that writes no triangle data)
  --sah-traversal-cost K       SAH K_T (default 1)
  --sah-intersect-cost K       SAH K_I (default 1)
  -fpb N, --rebuild-every N    full rebuild every N frames, refit in between (default 1);
                               auto: refit, and rebuild by --rebuild-rule
  --rebuild-rule RULE          how -fpb auto decides: cost (the default): rebuild once the extra
                               render time the refitted trees cost since the last build reaches
                               that build's measured time (ski rental; until a frame has been
                               rendered, by the threshold); threshold: rebuild when the refitted
                               tree's SAH cost has grown past --rebuild-threshold times its cost
                               after the last build
  --rebuild-threshold X        the threshold rule's factor (default 1.3; at least 1); given
                               without --rebuild-rule, it picks the threshold rule
  --async-rebuild MODE         -fpb auto's rebuilds on a worker thread while frames go on with
                               the refitted tree (Ize et al. 2007); the new tree, refitted to
                               the current frame, replaces it: MODE ready, at the first frame
                               after it is ready (timing decides which); MODE N, exactly N
                               frames after the frame that asked, waiting if need be (the same
                               frames on every run). Default: off (the rebuild is at once)
  --shutter S                  motion blur: each frame's shutter is open for the fraction S in
                               [0, 1] of the frame interval, from frame f towards f + 1 (0: off);
                               camera rays get stratified times in it, secondary rays keep their
                               camera ray's; structures bvh8 (the default then), brute, embree
  --shutter-offset O           the shutter opens at frame f + O, O in [-1, 1] (default 0;
                               -S/2 centres it on the frame)
  --watertight                 watertight ray/triangle test (Woop, Benthin and Wald 2013) and
                               box tests widened to match: no ray slips between triangles that
                               share an edge or vertex (default: Moeller-Trumbore)
  --list-structures            list the structures and exit

rendering and output
  --render MODE                raycast (default: one shadow ray, Lambert), whitted (mirror
                               reflection and refraction with Fresnel), ao (ambient occlusion),
                               path (path tracing with next-event estimation, Reinhard tone map)
  --spp N                      samples per pixel (default 1: the pixel centre)
  --max-depth N                whitted recursion depth / path bounces (default 5)
  --ao-samples N               AO rays per hit (default 16)
  --ao-distance D              AO ray length (default: a quarter of the scene diagonal)
  -res W H, --res WxH          image size (default 512 512; also -res WxH, --res=WxH)
  -th N, --threads N           render threads, and build threads unless --build-threads (default 1)
  --build-threads N            threads of every build (default: -th)
  -f, --loop                   show the animation in the viewer, in an endless loop
  --headless-loop              the endless loop without a window (until Ctrl-C)
  --view-script "CMDS"         drive the viewer: wait N; key NAME; screenshot PATH; quit
  -save, --save                write a PNG per frame into the output folder
  --exr                        with -save, also write linear radiance as frame_NNNNN.exr
  --out DIR                    output folder (default out); frames are frame_NNNNN.png
  -statsFile P, --stats-file P per-frame statistics: CSV, or JSON Lines if P ends .json/.jsonl
  --resume                     with -save: skip the frames whose frame_NNNNN.png (and .exr)
                               in --out is whole and the right size; render only the rest
                               (-statsFile keeps the rows of the skipped frames)
  -q, --quiet                  no progress lines

cluster (atracer started by mpirun or srun; README "Rendering on a cluster")
  --distribute frames|tiles    frames (default): rank 0 hands out chunks of frames; tiles:
                               the ranks share the blocks of each frame, rank 0 writes it
  --chunk N                    frames per chunk (rounded up to whole -fpb periods; default:
                               chunks that shrink as the job nears its end)
  -h, --help                   this text
  --version                    print the version
)";
}

}  // namespace atracer
