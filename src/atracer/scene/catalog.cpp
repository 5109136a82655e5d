#include "atracer/scene/catalog.h"
#include "atracer/scene/scene_request.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>

#include "atracer/scene/aff_loader.h"
#include "atracer/scene/forest.h"
#include "atracer/scene/gltf_loader.h"
#include "atracer/scene/instanced_frame.h"
#include "atracer/scene/instancing.h"
#include "atracer/scene/obj_loader.h"
#include "atracer/scene/ply_loader.h"
#include "atracer/scene/procedural.h"
#include "atracer/util/error.h"
#include "atracer/util/file_io.h"
#include "atracer/util/fs.h"
#include "atracer/util/parse.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace atracer {

extern const char* const kBuiltinCatalogJson;  // generated from scenes/catalog.json

FrameRange FrameRange::parse(const std::string& text) {
  const std::string shown = "frame range '" + cap_token(text, 40) + "'";
  auto number = [&](const std::string& s) {
    std::size_t n = 0;
    // (found by fuzz_catalog: std::stoull threw an uncaught out_of_range on 30 digits)
    const ParseStatus st = try_parse_number(s, n);
    if (st == ParseStatus::OutOfRange) throw Error(shown + ": frame " + cap_token(s, 40) + " is out of range");
    if (st != ParseStatus::Ok) throw Error(shown + ": expected A:B with zero-based frame numbers A <= B");
    return n;
  };
  const auto colon = text.find(':');
  FrameRange r;
  r.first = number(text.substr(0, colon));
  r.last = colon == std::string::npos ? r.first : number(text.substr(colon + 1));
  if (r.first > r.last) throw Error(shown + ": first frame is after the last");
  return r;
}

namespace {

/// Frames [first, last] of another source.

/// A JSON number as a finite float: 1e300 must not reach a double-to-float conversion (UB).
float float_of(const json& v, const std::string& where) {
  const double d = v.is_number() ? v.get<double>() : std::nan("");
  if (!v.is_number()) throw Error(where + ": expected a number, got " + cap_token(v.dump()));
  if (!(std::fabs(d) <= static_cast<double>(std::numeric_limits<float>::max())))
    throw Error(where + ": " + cap_token(v.dump()) + " is beyond the float range");
  return static_cast<float>(d);
}

Vec3 vec3_of(const json& j, const std::string& where) {
  if (!j.is_array() || j.size() != 3 || !j[0].is_number() || !j[1].is_number() || !j[2].is_number())
    throw Error(where + ": expected an array of 3 numbers");
  return {float_of(j[0], where), float_of(j[1], where), float_of(j[2], where)};
}

/// A colour or radiance: every component finite and >= 0, at most 1e30 (so that
/// colour x intensity x cosine stays finite: 1e38 x 1e38 gave inf pixels).
Vec3 radiance_of(const json& j, const std::string& where) {
  const Vec3 c = vec3_of(j, where);
  for (const float x : {c.x, c.y, c.z})
    if (!(x >= 0 && x <= 1e30f)) throw Error(where + ": expected components in [0, 1e30], got " + cap_token(j.dump()));
  return c;
}

/// j[key], which must be there.
const json& required(const json& j, const char* key, const std::string& where) {
  if (!j.contains(key)) throw Error(where + ": missing key '" + key + "'");
  return j[key];
}

/// j[key] as a string, or fallback when absent.
std::string string_of(const json& j, const char* key, const std::string& fallback, const std::string& where) {
  if (!j.contains(key)) return fallback;
  if (!j[key].is_string()) throw Error(where + "." + key + ": expected a string, got " + cap_token(j[key].dump()));
  return j[key].get<std::string>();
}

/// j[key] as a float, or fallback when absent.
float float_at(const json& j, const char* key, float fallback, const std::string& where) {
  return j.contains(key) ? float_of(j[key], where + "." + key) : fallback;
}

void check_keys(const json& j, std::initializer_list<const char*> allowed, const std::string& where) {
  if (!j.is_object()) throw Error(where + ": expected an object");
  for (const auto& [key, value] : j.items()) {
    bool ok = false;
    for (const char* a : allowed) ok = ok || key == a;
    if (!ok) throw Error(where + ": unknown key " + quote_token(key));
  }
}

/// j[key] as a whole number in [lo, hi], or fallback when absent ("frames": -1 must not wrap to 2^32 - 1).
double whole_number(const json& j, const char* key, double fallback, double lo, double hi, const std::string& where) {
  if (!j.contains(key)) return fallback;
  const json& v = j[key];
  const double d = v.is_number() ? v.get<double>() : std::nan("");
  if (!(d >= lo && d <= hi) || d != std::floor(d)) {
    char range[80];
    std::snprintf(range, sizeof range, "a whole number in [%.0f, %.0f]", lo, hi);
    throw Error(where + "." + key + ": expected " + range + ", got " + cap_token(v.dump()));
  }
  return d;
}

/// validate_camera(), its message naming the key to fix ("scenes.x.camera.eye: the eye is
/// not a finite point ..."). The key is told by the subject validate_camera() names, so
/// its checks stay in one place; a message of another subject keeps `where` alone.
void validate_catalog_camera(const Camera& cam, const json& c, const std::string& where) {
  try {
    validate_camera(cam, "");
  } catch (const Error& e) {
    std::string what = e.what();
    if (what.rfind(": ", 0) == 0) what.erase(0, 2);
    const char* key = nullptr;
    // "the eye and the look-at point coincide" is the look-at's to fix, as "the look-at point ..." is.
    const bool look_at = what.find("coincide") != std::string::npos || what.rfind("the look-at point", 0) == 0;
    if (look_at) key = "look_at";
    else if (what.rfind("the eye", 0) == 0) key = "eye";
    else if (what.rfind("the up vector", 0) == 0) key = "up";
    else if (what.rfind("the field of view", 0) == 0) key = "fov";
    if (!key) throw Error(where + ": " + what);
    std::string note;
    if (!c.contains(key)) {  // up and fov have defaults: say which was used
      const Camera d;
      char buf[96];
      if (std::string(key) == "up")
        std::snprintf(buf, sizeof buf, " (not given: the default [%g, %g, %g])", double(d.up.x), double(d.up.y), double(d.up.z));
      else std::snprintf(buf, sizeof buf, " (not given: the default %g)", double(d.fov_y));
      note = buf;
    }
    throw Error(where + "." + key + ": " + what + note);
  }
}

SceneSpec parse_spec(const std::string& name, const json& j, const std::string& where) {
  check_keys(j, {"description", "generator", "params", "path", "frames", "camera", "light", "animation", "sky", "area_lights",
                 "smooth", "tessellation", "flatten", "fps", "gltf_animation", "gltf_camera"}, where);
  SceneSpec s;
  s.name = name;
  s.description = string_of(j, "description", "", where);
  s.generator = string_of(j, "generator", "", where);
  s.path = string_of(j, "path", "", where);
  if (s.generator.empty() == s.path.empty()) throw Error(where + ": give exactly one of 'generator' and 'path'");
  // Each generator's parameters: whole numbers in [min, max] (triangle
  // indices are 32-bit; seeds are exact in a double up to 2^53).
  // Text parameters (forest's mesh) take min and max as their length's bounds.
  struct Param { const char* name; double min, max; bool text = false; };
  static const std::map<std::string, std::vector<Param>> generators = {
      {"marbles", {{"marbles", 1, 100000}, {"frames", 1, 100000}, {"rings", 2, 1024}, {"seed", 0, 9007199254740992.0}}},
      {"random", {{"triangles", 1, 1431655765}, {"seed", 0, 9007199254740992.0}}},
      {"forest", {{"mesh", 1, 4096, true}, {"instances", 1, 1000000}, {"frames", 1, 100000}, {"seed", 0, 9007199254740992.0}}}};
  const auto gen = generators.find(s.generator);
  if (!s.generator.empty() && gen == generators.end())
    throw Error(where + ".generator: unknown generator '" + s.generator + "' (known: marbles, random, forest)");
  if (j.contains("params")) {
    if (!j["params"].is_object()) throw Error(where + ".params: expected an object");
    if (gen == generators.end()) throw Error(where + ".params: only a generator takes parameters");
    for (const auto& [key, v] : j["params"].items()) {
      const std::string k = key;  // clang 14 cannot capture a structured binding in a lambda
      const std::string at = where + ".params." + k;
      const auto known = std::find_if(gen->second.begin(), gen->second.end(), [&](const Param& p) { return k == p.name; });
      if (known == gen->second.end()) throw Error(at + ": '" + s.generator + "' has no parameter '" + k + "'");
      if (known->text) {
        if (!v.is_string() || v.get<std::string>().empty()) throw Error(at + ": expected a catalog scene's name or a path, got " + cap_token(v.dump()));
        if (static_cast<double>(v.get<std::string>().size()) > known->max)
          throw Error(at + ": longer than " + std::to_string(static_cast<int>(known->max)) + " characters");
        s.text_params[k] = v.get<std::string>();
        continue;
      }
      if (!v.is_number()) throw Error(at + ": expected a number");
      const double d = v.get<double>();
      if (!(d >= known->min && d <= known->max) || d != std::floor(d)) {
        char range[80];
        std::snprintf(range, sizeof range, "a whole number in [%.0f, %.0f]", known->min, known->max);
        throw Error(at + ": expected " + range + ", got " + v.dump());
      }
      s.params[k] = d;
    }
  }
  if (j.contains("flatten")) {
    if (!j["flatten"].is_boolean()) throw Error(where + ".flatten: expected true or false, got " + cap_token(j["flatten"].dump()));
    s.flatten = j["flatten"].get<bool>();
  }
  if (j.contains("smooth")) {
    if (!j["smooth"].is_boolean()) throw Error(where + ".smooth: expected true or false, got " + cap_token(j["smooth"].dump()));
    s.smooth = j["smooth"].get<bool>();
  }
  if (j.contains("fps")) s.fps = static_cast<unsigned>(whole_number(j, "fps", 30, 1, 1000, where));
  for (const char* key : {"gltf_animation", "gltf_camera"})
    if (j.contains(key)) {
      std::string v = string_of(j, key, "", where);
      if (v.empty()) throw Error(where + "." + key + ": expected an index or a name");
      (key[5] == 'a' ? s.gltf_animation : s.gltf_camera) = std::move(v);
    }
  if (j.contains("tessellation"))
    s.tessellation = static_cast<unsigned>(whole_number(j, "tessellation", 16, kMinTessellation, kMaxTessellation, where));
  if (j.contains("frames")) {
    if (!j["frames"].is_string()) throw Error(where + ".frames: expected a string \"A:B\"");
    try {
      s.frames = FrameRange::parse(j["frames"].get<std::string>());
    } catch (const Error& e) {
      throw Error(where + ".frames: " + e.what());
    }
  }
  if (j.contains("camera")) {
    const json& c = j["camera"];
    check_keys(c, {"eye", "look_at", "up", "fov"}, where + ".camera");
    Camera cam;
    cam.eye = vec3_of(required(c, "eye", where + ".camera"), where + ".camera.eye");
    cam.look_at = vec3_of(required(c, "look_at", where + ".camera"), where + ".camera.look_at");
    if (c.contains("up")) cam.up = vec3_of(c["up"], where + ".camera.up");
    cam.fov_y = float_at(c, "fov", 45.0f, where + ".camera");
    validate_catalog_camera(cam, c, where + ".camera");
    s.camera = cam;
  }
  if (j.contains("light")) {
    const json& l = j["light"];
    check_keys(l, {"position", "color", "intensity"}, where + ".light");
    PointLight light;
    light.position = vec3_of(required(l, "position", where + ".light"), where + ".light.position");
    if (l.contains("color")) light.color = radiance_of(l["color"], where + ".light.color");
    light.intensity = float_at(l, "intensity", 1.0f, where + ".light");
    if (!(light.intensity >= 0 && light.intensity <= 1e30f))
      throw Error(where + ".light.intensity: expected a number in [0, 1e30], got " + std::to_string(light.intensity));
    if (!std::isfinite(max_component(light.color) * light.intensity * 1e6f))
      throw Error(where + ".light: colour times intensity is too large to render");
    s.light = light;
  }
  if (j.contains("sky")) s.sky = radiance_of(j["sky"], where + ".sky");
  if (j.contains("area_lights")) {
    if (!j["area_lights"].is_array()) throw Error(where + ".area_lights: expected an array");
    for (const json& a : j["area_lights"]) {
      check_keys(a, {"corner", "u", "v", "radiance"}, where + ".area_lights[]");
      const std::string at = where + ".area_lights[]";
      s.area_lights.push_back({vec3_of(required(a, "corner", at), at + ".corner"), vec3_of(required(a, "u", at), at + ".u"),
                               vec3_of(required(a, "v", at), at + ".v"), radiance_of(required(a, "radiance", at), at + ".radiance")});
    }
  }
  if (j.contains("animation")) {
    const json& a = j["animation"];
    check_keys(a, {"kind", "frames", "seed"}, where + ".animation");
    required(a, "kind", where + ".animation");
    s.animation = string_of(a, "kind", "", where + ".animation");
    if (s.animation != "explode" && s.animation != "rigid" && s.animation != "deform")
      throw Error(where + ".animation.kind: unknown animation " + quote_token(s.animation) + " (known: explode, rigid, deform)");
    s.animation_frames = static_cast<unsigned>(whole_number(a, "frames", 16, 1, 100000, where + ".animation"));
    s.animation_seed = static_cast<std::uint64_t>(whole_number(a, "seed", 1, 0, 9007199254740992.0, where + ".animation"));
  }
  return s;
}

double param(const SceneSpec& s, const std::string& key, double fallback) {
  const auto it = s.params.find(key);
  return it == s.params.end() ? fallback : it->second;
}

}  // namespace

Catalog Catalog::parse(const std::string& json_text, const std::string& source) {
  json j;
  try {
    j = json::parse(json_text);
  } catch (const json::exception& e) {  // parse_error, and out_of_range for numbers that overflow (found by fuzz_catalog)
    throw Error(source, 0, std::string("invalid JSON: ") + e.what());
  }
  Catalog c;
  try {
    check_keys(j, {"scenes"}, source);
    if (!j.contains("scenes") || !j["scenes"].is_object()) throw Error(source + ": expected an object 'scenes'");
    for (const auto& [name, spec] : j["scenes"].items())
      c.specs_[name] = parse_spec(name, spec, source + ": scenes." + name);
    // A forest plants one mesh: a scene of this catalog that is no forest
    // (or of the built-in one, checked when it loads), or a path.
    for (const auto& [name, spec] : c.specs_) {
      if (spec.generator != "forest") continue;
      const std::string at = source + ": scenes." + name + ".params.mesh";
      const auto mesh = spec.text_params.find("mesh");
      if (mesh == spec.text_params.end()) throw Error(at + ": a forest needs a mesh (a catalog scene's name or a path)");
      const SceneSpec* m = c.find(mesh->second);
      if (m && m->generator == "forest") throw Error(at + ": " + quote_token(mesh->second) + " is a forest itself (a forest plants one mesh)");
    }
  } catch (const json::exception& e) {
    throw Error(source, 0, std::string("bad catalog entry: ") + e.what());
  }
  return c;
}

Catalog Catalog::load(const std::string& path) {
  return parse(read_input_file(path, "catalog file"), path);
}

const Catalog& Catalog::builtin() {
  static const Catalog catalog = parse(kBuiltinCatalogJson, "builtin catalog");
  return catalog;
}

std::vector<std::string> Catalog::names() const {
  std::vector<std::string> n;
  for (const auto& [name, spec] : specs_) n.push_back(name);
  return n;
}

const SceneSpec* Catalog::find(const std::string& name) const {
  const auto it = specs_.find(name);
  return it == specs_.end() ? nullptr : &it->second;
}

Scene Catalog::load(const std::string& name, const std::string& scene_root, const LoadOptions& options) const {
  const SceneSpec* s = find(name);
  if (!s) {
    std::string known;
    for (const auto& n : names()) known += (known.empty() ? "" : ", ") + n;
    throw Error("unknown scene " + quote_token(name) + " (catalog scenes: " + known + ")");
  }
  Scene scene = load_scene_spec(*s, scene_root, options, this);
  scene.name = name;
  return scene;
}

void apply_shading(Scene& scene, const LoadOptions& options) {
  if (!options.smooth) return;
  scene.smooth = *options.smooth;
  if (!*options.smooth) scene.drop_normals();  // --flat
  if (scene.instancing && scene.instancing->soupless) {  // the meshes are what shades
    auto inst = std::make_shared<Instancing>(*scene.instancing);
    for (Scene& m : inst->meshes) apply_shading(m, options);
    scene.instancing = std::move(inst);
  }
}

Scene load_named_or_path(const std::string& name_or_path, const std::string& scene_root, const LoadOptions& options) {
  SceneRequest r = SceneRequest::named_or_path(name_or_path, scene_root);
  r.load = options;
  Scene scene = load_scene(r);
  ensure_camera_and_light(scene);
  return scene;
}

Scene load_scene_path(const std::string& spec, const LoadOptions& options) {
  const std::string ext = fs::path(spec).extension().string();
  const FrameLoading frame_loading = options.stream_frames.value_or(false) ? FrameLoading::streamed : FrameLoading::automatic;
  Scene scene;
  if (ext == ".aff" || ext == ".AFF") {
    AffOptions aff;
    aff.tessellation = options.tessellation.value_or(aff.tessellation);
    scene = load_aff(spec, aff);
  } else if (ext == ".ply" || ext == ".PLY") {
    // A frame pattern or glob that names no file as it is: one PLY a frame.
    const bool sequence = (FramePattern::parse(spec) || spec.find_first_of("*?[") != std::string::npos) && !path_exists(spec);
    scene = sequence ? load_ply_sequence(expand_frame_files(spec, ".ply"), PlyReader::fast, frame_loading)
                     : load_ply(spec);
  } else if (ext == ".gltf" || ext == ".glb" || ext == ".GLTF" || ext == ".GLB") {
    GltfOptions gltf;
    gltf.fps = options.fps.value_or(30);
    gltf.animation = options.gltf_animation.value_or("all");
    gltf.camera = options.gltf_camera.value_or("");
    scene = load_gltf(spec, gltf);
  } else {
    const std::vector<std::string> files = expand_frame_files(spec, ".obj");
    const std::string first_ext = fs::path(files.front()).extension().string();
    if (first_ext != ".obj" && first_ext != ".OBJ")
      throw Error(files.front(), 0, "unknown scene format '" + first_ext + "' (supported: .obj, .ply, .aff, .gltf, .glb)");
    scene = load_obj_sequence(files, ObjReader::fast, frame_loading);
  }
  apply_shading(scene, options);
  return scene;
}

Scene select_frames(Scene scene, const FrameRange& range) {
  const std::size_t n = scene.frame_count();
  if (range.last >= n)
    throw Error(scene.name, 0, "frame range " + std::to_string(range.first) + ":" + std::to_string(range.last) +
                                   " is outside the scene's frames 0:" + std::to_string(n - 1));
  const std::size_t count = range.last - range.first + 1;
  if (count == n) return scene;
  scene.frames = std::make_shared<SubrangeFrames>(scene.frames, range.first, count);
  if (scene.instancing) scene.instancing = scene.instancing->subrange(range.first, count);
  if (!scene.topologies.empty()) {
    scene.topologies = std::vector<std::shared_ptr<const FrameTopology>>(
        scene.topologies.begin() + static_cast<std::ptrdiff_t>(range.first), scene.topologies.begin() + static_cast<std::ptrdiff_t>(range.last + 1));
    scene.take_topology_of_first_frame();
  }
  if (!scene.frame_cameras.empty())
    scene.frame_cameras = std::vector<Camera>(scene.frame_cameras.begin() + static_cast<std::ptrdiff_t>(range.first),
                                              scene.frame_cameras.begin() + static_cast<std::ptrdiff_t>(range.last + 1));
  return scene;
}

namespace {
/// The forest of its "mesh": a scene of `catalog` by that name (not a forest
/// itself), else a path (relative to the scene root).
Scene load_forest(const SceneSpec& s, const std::string& scene_root, const LoadOptions& options, const Catalog& catalog) {
  const auto it = s.text_params.find("mesh");
  if (it == s.text_params.end()) throw Error("scene " + quote_token(s.name) + ": a forest needs params.mesh (a catalog scene or a path)");
  const std::string& name = it->second;
  LoadOptions mesh_options = options;
  mesh_options.flatten.reset();
  Scene mesh;
  const Catalog* from = &catalog;
  const SceneSpec* spec = catalog.find(name);
  if (!spec) spec = (from = &Catalog::builtin())->find(name);
  if (spec) {
    if (spec->generator == "forest") throw Error("scene " + quote_token(s.name) + ": its mesh " + quote_token(name) + " is a forest itself");
    mesh = load_scene_spec(*spec, scene_root, mesh_options, from);
    mesh.name = name;
  } else {
    fs::path p(name);
    if (p.is_relative()) p = fs::path(scene_root) / p;
    mesh = load_scene_path(p.string(), mesh_options);
  }
  ForestParams fp;
  fp.instances = static_cast<unsigned>(param(s, "instances", fp.instances));
  fp.frames = static_cast<unsigned>(param(s, "frames", fp.frames));
  fp.seed = static_cast<std::uint64_t>(param(s, "seed", 1));
  return make_forest(mesh, fp);
}
}  // namespace

Scene load_scene_spec(const SceneSpec& s, const std::string& scene_root, const LoadOptions& options_in, const Catalog* catalog) {
  // The command line's options win over the catalog's.
  LoadOptions options = options_in;
  if (!options.tessellation) options.tessellation = s.tessellation;
  if (!options.fps) options.fps = s.fps;
  if (!options.gltf_animation) options.gltf_animation = s.gltf_animation;
  if (!options.gltf_camera) options.gltf_camera = s.gltf_camera;
  if (!options.smooth) options.smooth = s.smooth;
  if (!options.flatten) options.flatten = s.flatten;
  Scene scene;
  if (s.generator == "marbles") {
    MarblesParams p;
    p.marbles = static_cast<unsigned>(param(s, "marbles", p.marbles));
    p.frames = static_cast<unsigned>(param(s, "frames", p.frames));
    p.sphere_rings = static_cast<unsigned>(param(s, "rings", p.sphere_rings));
    p.seed = static_cast<std::uint64_t>(param(s, "seed", 1));
    scene = make_marbles(p);
  } else if (s.generator == "random") {
    scene = make_random_triangles(static_cast<std::size_t>(param(s, "triangles", 10000)),
                                  static_cast<std::uint64_t>(param(s, "seed", 1)));
  } else if (s.generator == "forest") {
    scene = load_forest(s, scene_root, options, catalog ? *catalog : Catalog::builtin());
  } else if (!s.generator.empty()) {
    throw Error("scene '" + s.name + "': unknown generator '" + s.generator + "' (known: marbles, random, forest)");
  } else {
    fs::path p(s.path);
    if (p.is_relative()) p = fs::path(scene_root) / p;
    LoadOptions file_options = options;
    file_options.smooth.reset();  // applied once below, for generated scenes too
    scene = load_scene_path(p.string(), file_options);
  }
  apply_shading(scene, options);
  if (s.frames) scene = select_frames(std::move(scene), *s.frames);
  if (!s.animation.empty()) scene = make_animation(scene, s.animation, s.animation_frames, s.animation_seed);
  if (s.camera) { scene.camera = *s.camera; scene.has_camera = true; scene.camera_given = true; }
  if (s.light) { scene.light = *s.light; scene.has_light = true; }
  if (s.sky) scene.sky = *s.sky;
  if (!s.area_lights.empty()) scene.area_lights = s.area_lights;
  if (options.flatten.value_or(false)) flatten_instances(scene);
  ensure_camera_and_light(scene);
  return scene;
}

std::string default_scene_root() {
  if (const char* env = std::getenv("ATRACER_SCENE_ROOT"); env && *env) return env;
  if (is_directory_path("../shared/scenes")) return "../shared/scenes";
  return ATRACER_SOURCE_DIR "/../shared/scenes";
}

}  // namespace atracer
