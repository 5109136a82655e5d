// `atracer bench`'s options (bench.h): BenchOptions::apply_quick (--quick's
// defaults), parse_bench_options (the flags, with the scene and structure
// names checked) and bench_usage.
#include <sstream>

#include "atracer/accel/accel.h"
#include "atracer/accel/motion_accel.h"
#include "atracer/app/bench.h"
#include "atracer/app/options.h"
#include "atracer/scene/catalog.h"
#include "atracer/util/error.h"
#include "atracer/util/parse.h"

namespace atracer {

void BenchOptions::apply_quick() {
  quick = true;
  resolution = 256;
  reps = 3;
  frames = 4;
  scenes = {"wooddoll", "hand", "toasters", "kitchen", "exploding-dragon", "sponza"};
  grid_bins = {16, 64, 256};
  grid_mlt = {4, 16, 64};
}

namespace {

std::vector<std::string> split(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  for (std::string w; std::getline(ss, w, ',');)
    if (!w.empty()) out.push_back(w);
  return out;
}

unsigned to_unsigned(const std::string& flag, const std::string& v, unsigned lo, unsigned hi) {
  unsigned x = 0;
  if (try_parse_number(v, x) != ParseStatus::Ok || x < lo || x > hi)
    throw UsageError(flag + ": expected a whole number in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " + quote_token(v));
  return x;
}

}  // namespace

BenchOptions parse_bench_options(const std::vector<std::string>& args) {
  BenchOptions o;
  bool quick = false;
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= args.size()) throw UsageError(a + ": missing value");
      return args[++i];
    };
    if (a == "--quick") quick = true;
    else if (a == "--animation") o.animation = true;
    else if (a == "--motion-blur") o.motion_blur = true;
    else if (a == "--scale") o.scale = true;
    else if (a == "--scale-sizes") {
      o.scale_sizes.clear();
      for (const auto& n : split(value())) o.scale_sizes.push_back(to_unsigned("--scale-sizes", n, 1, 1u << 30));
    }
    else if (a == "--animation-frames") o.animation_frames = to_unsigned(a, value(), 1, 100000);
    else if (a == "--scenes") o.scenes = split(value());
    else if (a == "--structures") o.structures = split(value());
    else if (a == "--vs") o.baseline = value();
    else if (a == "--grid-structure") o.grid_structure = value();
    else if (a == "--grid-scene") o.grid_scene = value();
    else if (a == "--res") o.resolution = to_unsigned(a, value(), 8, 4096);
    else if (a == "--reps") o.reps = to_unsigned(a, value(), 1, 1000);
    else if (a == "--frames") o.frames = to_unsigned(a, value(), 1, 100000);
    else if (a == "--threads") { o.threads.clear(); for (const auto& t : split(value())) o.threads.push_back(to_unsigned("--threads", t, 1, 1024)); }
    else if (a == "--out") o.out_dir = value();
    else if (a == "--split") {
      const std::string v = value();
      if (!parse_four_way_split(v, o.split)) throw UsageError(std::string("--split: expected ") + kFourWaySplitNames + ", got " + quote_token(v));
    }
    else if (a == "--quality") {
      const std::string v = value();
      if (!parse_build_quality(v, o.quality)) throw UsageError("--quality: expected medium, high or auto, got " + quote_token(v));
    }
    else if (a == "--scene-root") o.scene_root = value();
    else if (a == "-h" || a == "--help") throw UsageError(bench_usage());
    else throw UsageError("bench: unknown option " + quote_token(a) + " (see atracer bench --help)");
  }
  if ((o.animation ? 1 : 0) + (o.motion_blur ? 1 : 0) + (o.scale ? 1 : 0) > 1)
    throw UsageError("bench: --animation, --motion-blur and --scale are runs of their own: give one");
  if (o.scale) {
    bool scenes_given = false, structures_given = false;
    for (const auto& a : args) {
      scenes_given = scenes_given || a == "--scenes";
      structures_given = structures_given || a == "--structures";
    }
    if (!scenes_given) o.scenes = {"dragon", "marbles"};
    if (!structures_given) o.structures = {"bvh8"};
    std::sort(o.scale_sizes.begin(), o.scale_sizes.end());
  }
  if (o.motion_blur) {
    bool scenes_given = false, structures_given = false;
    for (const auto& a : args) {
      scenes_given = scenes_given || a == "--scenes";
      structures_given = structures_given || a == "--structures";
    }
    if (!scenes_given) o.scenes = {"exploding-dragon", "robots", "wooddoll"};
    if (!structures_given) o.structures = {"bvh8"};
    for (const auto& st : o.structures)
      try { (void)make_motion_accel(st); } catch (const Error& e) { throw UsageError(std::string("--structures: ") + e.what()); }
  }
  // Names are checked now: an unknown one is a usage error, not an empty table.
  const Catalog& catalog = Catalog::builtin();
  for (const auto& sc : o.scenes)
    if (!catalog.find(sc)) throw UsageError("--scenes: unknown scene " + quote_token(sc) + " (see atracer --list-scenes)");
  if (!o.grid_scene.empty() && !catalog.find(o.grid_scene))
    throw UsageError("--grid-scene: unknown scene " + quote_token(o.grid_scene));
  for (const std::string* n : {&o.baseline, &o.grid_structure})
    if (!n->empty()) try { make_accel(*n); } catch (const Error& e) { throw UsageError(e.what()); }
  for (const auto& st : o.structures)
    try { make_accel(st); } catch (const Error& e) { throw UsageError(std::string("--structures: ") + e.what()); }
  if (quick) {
    // --quick sets the quick defaults; flags given with it still win.
    BenchOptions q = o;
    q.apply_quick();
    for (std::size_t i = 0; i < args.size(); ++i) {
      const std::string& a = args[i];
      if (a == "--scenes") q.scenes = o.scenes;
      else if (a == "--res") q.resolution = o.resolution;
      else if (a == "--reps") q.reps = o.reps;
      else if (a == "--frames") q.frames = o.frames;
    }
    return q;
  }
  return o;
}

std::string bench_usage() {
  return "usage: atracer bench [--quick] [--scenes a,b] [--structures x,y] [--vs NAME] [--res N] [--reps N]\n"
         "                     [--frames N] [--threads 1,2] [--grid-structure NAME] [--grid-scene NAME] [--out DIR]\n"
         "                     [--scene-root DIR] [--split thesis|optimal|interval|visit|wide] [--quality medium|high|auto] [--animation [--animation-frames 100]]\n"
         "                     [--motion-blur] [--scale [--scale-sizes 100000,1000000,4000000,16000000]]";
}

}  // namespace atracer
