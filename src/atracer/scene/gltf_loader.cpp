#include "atracer/scene/gltf_loader.h"

#include <tiny_gltf.h>

#include <algorithm>
#include <cstdio>
#include <cmath>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>

#include "atracer/scene/gltf_accessors.h"
#include "atracer/scene/gltf_animation.h"
#include "atracer/scene/gltf_material.h"
#include "atracer/scene/gltf_mesh.h"
#include "atracer/scene/gltf_view.h"
#include "atracer/scene/instancing.h"
#include "atracer/scene/procedural_util.h"
#include "atracer/util/error.h"
#include "atracer/util/file_io.h"
#include "atracer/util/memory.h"
#include "atracer/util/parse.h"

namespace atracer {
namespace {

namespace fs = std::filesystem;
using gltf::Accessors;

/// External buffers and images go through read_input_file (which refuses
/// devices, FIFOs and folders), only where the options allow them, and only
/// inside the file's own folder (no `../` or absolute URI reads another
/// file; tinygltf would also try the working directory).
struct Files {
  bool allowed = true;
  fs::path base;  ///< The canonical folder of the file.
};
bool inside(const Files& f, const std::string& path) {
  std::error_code ec;
  const fs::path p = fs::weakly_canonical(path, ec);
  if (ec || f.base.empty()) return false;
  const std::string b = f.base.string(), s = p.string();
  return s.size() > b.size() && s.compare(0, b.size(), b) == 0 && (b.back() == '/' || s[b.size()] == '/');
}
bool file_exists(const std::string& path, void* user) {
  const Files& f = *static_cast<Files*>(user);
  std::error_code ec;
  return f.allowed && inside(f, path) && fs::is_regular_file(path, ec);
}
std::string expand_path(const std::string& path, void*) { return path; }  // no ~ or $VARIABLE expansion
bool read_file(std::vector<unsigned char>* out, std::string* err, const std::string& path, void* user) {
  const Files& f = *static_cast<Files*>(user);
  if (!f.allowed || !inside(f, path)) {
    if (err) *err += "external file " + quote_token(path) + (f.allowed ? " lies outside the file's folder\n" : " is not read here\n");
    return false;
  }
  try {
    const std::string bytes = read_input_file(path, "glTF buffer");
    out->assign(bytes.begin(), bytes.end());
    return true;
  } catch (const Error& e) {
    if (err) *err += std::string(e.what()) + "\n";
    return false;
  }
}
bool write_file(std::string* err, const std::string&, const std::vector<unsigned char>&, void*) {
  if (err) *err += "atracer writes no glTF files\n";
  return false;
}
/// An image's bytes kept for gltf::read_materials to decode the ones a
/// material uses: a URI's (tinygltf's decoded data: URI or external file,
/// gone after this call); a buffer view's are read from the buffer later,
/// through the accessors' bounds checks (tinygltf hands those over unchecked).
bool keep_image(tinygltf::Image* image, const int index, std::string*, std::string*, int, int, const unsigned char* bytes, int size, void* user) {
  if (image->bufferView < 0 && bytes && size > 0)
    (*static_cast<std::map<int, std::string>*>(user))[index].assign(reinterpret_cast<const char*>(bytes), static_cast<std::size_t>(size));
  return true;
}

/// The checks tinygltf 2.7 leaves out, made before it sees the bytes: a
/// GLB's chunks within its length (its BIN chunk bound forgot the chunk's
/// 8-byte header and read past the input), and JSON nested at most 64 deep
/// (its extras parser recurses once a level: a 200 KB file of brackets
/// overflowed the stack).
void check_before_tinygltf(const std::string& bytes, const std::string& name, bool glb) {
  std::size_t json_begin = 0, json_end = bytes.size();
  if (glb) {
    auto u32 = [&](std::size_t at) {
      std::uint32_t v = 0;
      for (int k = 3; k >= 0; --k) v = (v << 8) | static_cast<unsigned char>(bytes[at + static_cast<std::size_t>(k)]);
      return v;
    };
    if (bytes.size() < 20) throw Error(name, 0, "a GLB file of " + std::to_string(bytes.size()) + " bytes is shorter than its 20-byte header");
    const std::uint64_t length = u32(8), json = u32(12);
    if (u32(4) != 2) throw Error(name, 0, "GLB version " + std::to_string(u32(4)) + " (expected 2)");
    if (length > bytes.size()) throw Error(name, 0, "its GLB header says " + std::to_string(length) + " bytes, the file has " + std::to_string(bytes.size()));
    if (u32(16) != 0x4E4F534Au || 20 + json > length) throw Error(name, 0, "its GLB JSON chunk does not fit the file");
    const std::uint64_t bin_at = 20 + ((json + 3) & ~std::uint64_t{3});
    if (bin_at + 8 <= length && bin_at + 8 + u32(static_cast<std::size_t>(bin_at)) > length)
      throw Error(name, 0, "its GLB BIN chunk of " + std::to_string(u32(static_cast<std::size_t>(bin_at))) + " bytes does not fit the file");
    json_begin = 20;
    json_end = static_cast<std::size_t>(20 + json);
  }
  int depth = 0;
  bool in_string = false;
  for (std::size_t i = json_begin; i < json_end; ++i) {
    const char c = bytes[i];
    if (in_string) {
      if (c == '\\') ++i;
      else if (c == '"') in_string = false;
    } else if (c == '"') {
      in_string = true;
    } else if (c == '[' || c == '{') {
      if (++depth > 64) throw Error(name, 0, "its JSON nests deeper than 64 levels (at byte " + std::to_string(i) + ")");
    } else if (c == ']' || c == '}') {
      --depth;
    }
  }
}

/// tinygltf's first error line, capped (a hostile file's text may be in it).
std::string first_line(const std::string& text) {
  const std::string line = text.substr(0, text.find('\n'));
  return cap_token(line.empty() ? "tinygltf could not read it" : line, 300);
}

/// Checks the node graph (children that exist, one parent each, no cycle)
/// and returns each node's parent (-1 for a root).
std::vector<int> parents_of(const tinygltf::Model& model, const Accessors& acc) {
  const std::size_t n = model.nodes.size();
  std::vector<int> parent(n, -1);
  for (std::size_t i = 0; i < n; ++i)
    for (int c : model.nodes[i].children) {
      if (c < 0 || static_cast<std::size_t>(c) >= n) acc.fail("nodes[" + std::to_string(i) + "].children", "node " + std::to_string(c) + " does not exist");
      if (parent[static_cast<std::size_t>(c)] != -1)
        acc.fail("nodes[" + std::to_string(c) + "]", "has two parents, nodes[" + std::to_string(parent[static_cast<std::size_t>(c)]) + "] and nodes[" +
                                                         std::to_string(i) + "]");
      parent[static_cast<std::size_t>(c)] = static_cast<int>(i);
    }
  // With one parent each, a walk up that meets its own path is a cycle.
  // Each node is walked over once: a walk stops at a node an earlier walk
  // found to reach a root (0 unseen, 1 on this walk's path, 2 reaches a root).
  std::vector<unsigned char> state(n, 0);
  std::vector<std::size_t> path;
  for (std::size_t i = 0; i < n; ++i) {
    path.clear();
    for (int p = static_cast<int>(i); p != -1 && state[static_cast<std::size_t>(p)] != 2; p = parent[static_cast<std::size_t>(p)]) {
      if (state[static_cast<std::size_t>(p)] == 1) acc.fail("nodes[" + std::to_string(p) + "]", "is its own ancestor (the node graph has a cycle)");
      state[static_cast<std::size_t>(p)] = 1;
      path.push_back(static_cast<std::size_t>(p));
    }
    for (std::size_t k : path) state[k] = 2;
  }
  return parent;
}

/// `info`'s lines on the file: its nodes, meshes, skins and animations
/// (the first 8 of each, named where the file names them).
std::vector<std::string> describe(const tinygltf::Model& model, const std::vector<std::size_t>& playing, std::size_t skinned, std::size_t morphed) {
  constexpr std::size_t kShown = 8;
  auto named = [](const std::string& kind, std::size_t i, const std::string& name) {
    return kind + "[" + std::to_string(i) + "]" + (name.empty() ? "" : " " + quote_token(name, 40));
  };
  auto list = [&](const char* title, std::size_t n, const std::function<std::string(std::size_t)>& item) {
    std::string line = std::string("glTF ") + title + ":";
    for (std::size_t i = 0; i < n && i < kShown; ++i) line += (i ? "; " : " ") + item(i);
    if (n > kShown) line += "; and " + std::to_string(n - kShown) + " more";
    return line;
  };
  std::vector<std::string> out;
  out.push_back(list("nodes", model.nodes.size(), [&](std::size_t i) {
    const tinygltf::Node& n = model.nodes[i];
    std::string s = named("nodes", i, n.name);
    if (n.mesh >= 0) s += " mesh " + std::to_string(n.mesh);
    if (n.skin >= 0) s += " skin " + std::to_string(n.skin);
    if (n.camera >= 0) s += " camera " + std::to_string(n.camera);
    if (!n.children.empty()) s += " (" + std::to_string(n.children.size()) + " children)";
    return s;
  }));
  out.push_back(list("meshes", model.meshes.size(), [&](std::size_t i) {
    const tinygltf::Mesh& m = model.meshes[i];
    std::string s = named("meshes", i, m.name) + " " + std::to_string(m.primitives.size()) + " primitives";
    if (!m.primitives.empty() && !m.primitives.front().targets.empty()) s += ", " + std::to_string(m.primitives.front().targets.size()) + " morph targets";
    return s;
  }));
  out.push_back(list("skins", model.skins.size(), [&](std::size_t i) { return named("skins", i, model.skins[i].name) + " " + std::to_string(model.skins[i].joints.size()) + " joints"; }));
  out.push_back(list("animations", model.animations.size(), [&](std::size_t i) {
    const bool plays = std::find(playing.begin(), playing.end(), i) != playing.end();
    return named("animations", i, model.animations[i].name) + " " + std::to_string(model.animations[i].channels.size()) + " channels" + (plays ? "" : " (not playing)");
  }));
  out.push_back("glTF deforming: " + std::to_string(skinned) + " skinned and " + std::to_string(morphed) + " morphed nodes");
  return out;
}

}  // namespace

Scene load_gltf_bytes(const std::string& bytes, const std::string& name, const std::string& base_dir, const GltfOptions& options) {
  if (!(options.fps > 0) || !(options.fps <= 1000)) throw Error(name, 0, "fps must be in (0, 1000]");
  const bool glb = bytes.size() >= 4 && bytes.compare(0, 4, "glTF") == 0;
  check_before_tinygltf(bytes, name, glb);
  tinygltf::TinyGLTF loader;
  Files files{options.external_files, {}};
  if (!base_dir.empty()) {
    std::error_code ec;
    files.base = fs::weakly_canonical(base_dir, ec);
  } else if (options.external_files) {
    std::error_code ec;
    files.base = fs::current_path(ec);
  }
  loader.SetFsCallbacks({file_exists, expand_path, read_file, write_file, &files});
  std::map<int, std::string> uri_images;
  loader.SetImageLoader(keep_image, &uri_images);
  tinygltf::Model model;
  std::string err, warn;
  if (bytes.size() > 0xFFFFFFFFu) throw Error(name, 0, "is larger than 4 GiB, more than a glTF file holds");
  const auto size = static_cast<unsigned int>(bytes.size());
  bool ok = false;
  try {
    ok = glb ? loader.LoadBinaryFromMemory(&model, &err, &warn, reinterpret_cast<const unsigned char*>(bytes.data()), size, base_dir)
             : loader.LoadASCIIFromString(&model, &err, &warn, bytes.data(), size, base_dir);
  } catch (const std::exception& e) {  // tinygltf's JSON parser may throw; the library throws only Error
    throw Error(name, 0, std::string("not a glTF file: ") + cap_token(e.what(), 200));
  }
  if (!ok) throw Error(name, 0, first_line(err));
  const Accessors acc(model, name);
  Scene scene;
  scene.name = fs::path(name).stem().string();
  if (!warn.empty()) scene.warnings.push_back(name + ": " + first_line(warn));
  // Required extensions: quantized attributes and punctual lights are read;
  // compressed geometry (Draco, meshopt) cannot be drawn without them; any
  // other (materials, texture transforms) changes only how the scene looks.
  for (std::size_t k = 0; k < model.extensionsRequired.size(); ++k) {
    const std::string& e = model.extensionsRequired[k];
    if (e == "KHR_mesh_quantization" || e == "KHR_lights_punctual") continue;
    if (e.find("draco") != std::string::npos || e.find("meshopt") != std::string::npos)
      acc.fail("extensionsRequired[" + std::to_string(k) + "]", quote_token(e) + " (compressed geometry) is not supported");
    scene.warnings.push_back(name + ": the required extension " + quote_token(e) + " is not applied");
  }
  const std::vector<int> parent = parents_of(model, acc);
  // The scene's roots: the default scene's, else the first scene's, else every parentless node.
  std::vector<int> roots;
  if (!model.scenes.empty()) {
    if (model.defaultScene < -1) acc.fail("scene", "scene " + std::to_string(model.defaultScene) + " does not exist");
    const int s = model.defaultScene >= 0 ? model.defaultScene : 0;
    if (static_cast<std::size_t>(s) >= model.scenes.size()) acc.fail("scene", "scene " + std::to_string(s) + " does not exist");
    for (int r : model.scenes[static_cast<std::size_t>(s)].nodes) {
      if (r < 0 || static_cast<std::size_t>(r) >= model.nodes.size())
        acc.fail("scenes[" + std::to_string(s) + "].nodes", "node " + std::to_string(r) + " does not exist");
      if (std::find(roots.begin(), roots.end(), r) != roots.end())
        acc.fail("scenes[" + std::to_string(s) + "].nodes", "node " + std::to_string(r) + " is listed twice");
      if (parent[static_cast<std::size_t>(r)] != -1)
        acc.fail("scenes[" + std::to_string(s) + "].nodes", "node " + std::to_string(r) + " is not a root (a child of nodes[" +
                                                                std::to_string(parent[static_cast<std::size_t>(r)]) + "])");
      roots.push_back(r);
    }
  } else {
    for (std::size_t i = 0; i < model.nodes.size(); ++i)
      if (parent[i] == -1) roots.push_back(static_cast<int>(i));
  }
  gltf::read_materials(model, acc, uri_images, scene);
  uri_images.clear();
  // Animation: the chosen animations (default all at once); frame k at k / fps.
  const std::vector<std::size_t> animations = gltf::select_animations(model, acc, options.animation);
  std::size_t skipped_weights = 0;
  auto anim = std::make_shared<const gltf::NodeAnimation>(model, acc, animations, parent, skipped_weights);
  if (skipped_weights) scene.warnings.push_back(name + ": " + std::to_string(skipped_weights) + " weights channels of nodes without morph targets skipped");
  const double frames_d = std::floor(static_cast<double>(anim->duration()) * options.fps) + 1;
  if (!(frames_d <= 1e6)) acc.fail("animations", "a duration of " + std::to_string(anim->duration()) + " s is more than a million frames");
  const auto frames = static_cast<std::size_t>(frames_d);
  const double fps = options.fps;
  // The instances: every node of the scene's tree that draws a mesh (depth
  // first). A rigid node's mesh is shared by every node that draws it; a
  // skinned or morphed node deforms a mesh of its own.
  auto inst = std::make_shared<Instancing>();
  inst->soupless = true;
  std::vector<std::unique_ptr<gltf::MeshData>> read(model.meshes.size());
  std::vector<int> mesh_of(model.meshes.size(), -1);
  std::vector<std::size_t> instance_node;
  std::vector<char> instance_skinned;
  std::vector<bool> in_scene(model.nodes.size(), false);
  std::size_t skipped_primitives = 0, unskinned = 0, skinned = 0, morphed = 0;
  std::uint64_t deform_bytes = 0;
  std::map<std::pair<std::size_t, std::size_t>, std::shared_ptr<const gltf::SkinBinding>> skin_of;  // (skin, mesh)
  std::vector<std::shared_ptr<const gltf::DeformBase>> base_of(model.meshes.size());
  // How many nodes of the tree draw each mesh: the last one may move its data.
  std::vector<std::size_t> uses(model.meshes.size(), 0);
  std::vector<int> todo = roots;
  while (!todo.empty()) {
    const tinygltf::Node& n = model.nodes[static_cast<std::size_t>(todo.back())];
    todo.pop_back();
    todo.insert(todo.end(), n.children.begin(), n.children.end());
    if (n.mesh >= 0 && static_cast<std::size_t>(n.mesh) < uses.size()) ++uses[static_cast<std::size_t>(n.mesh)];
  }
  std::vector<int> stack(roots.rbegin(), roots.rend());
  while (!stack.empty()) {
    const auto node = static_cast<std::size_t>(stack.back());
    stack.pop_back();
    in_scene[node] = true;
    const tinygltf::Node& n = model.nodes[node];
    for (auto c = n.children.rbegin(); c != n.children.rend(); ++c) stack.push_back(*c);
    if (n.mesh < 0) continue;
    const std::string at = "nodes[" + std::to_string(node) + "]";
    if (static_cast<std::size_t>(n.mesh) >= model.meshes.size()) acc.fail(at + ".mesh", "mesh " + std::to_string(n.mesh) + " does not exist");
    if (n.skin >= 0 && static_cast<std::size_t>(n.skin) >= model.skins.size()) acc.fail(at + ".skin", "skin " + std::to_string(n.skin) + " does not exist");
    const auto mi = static_cast<std::size_t>(n.mesh);
    if (!read[mi]) read[mi] = std::make_unique<gltf::MeshData>(gltf::read_mesh(model, acc, mi, scene.materials.size(), skipped_primitives));
    gltf::MeshData& md = *read[mi];
    const bool last = --uses[mi] == 0;
    if (md.mesh.indices.empty()) continue;  // no triangles
    const bool skin = n.skin >= 0 && md.influences > 0;
    unskinned += n.skin >= 0 && !skin;
    const std::vector<float>& rest = anim->rest(node).weights;
    const bool morph = !md.targets.empty() && (anim->weights_move(node) || std::any_of(rest.begin(), rest.end(), [](float w) { return w != 0; }));
    std::uint32_t mesh = 0;
    if (!skin && !morph) {
      // Its material ids index the scene's materials (a scene of instances
      // alone; Scene::validate checks them there): no copy a mesh.
      if (mesh_of[mi] < 0) {
        mesh_of[mi] = static_cast<int>(inst->meshes.size());
        inst->meshes.push_back(last ? std::move(md).rigid() : md.rigid());
      }
      mesh = static_cast<std::uint32_t>(mesh_of[mi]);
    } else {
      // A deforming node's own copy of the triangles, and the frame it keeps
      // (positions and normals): counted before they are made, as a file of
      // a few hundred bytes may name one big mesh from many skinned nodes.
      const Scene& tri = md.mesh;
      deform_bytes += 4 * (tri.indices.size() + tri.normal_indices.size() + tri.texcoord_indices.size() + tri.material_ids.size()) +
                      8 * tri.texcoords.size() + 24 * md.positions.size();
      require_memory(deform_bytes, "the deforming nodes' meshes", name + ": " + at);
      gltf::Deformation d;
      d.node = node;
      d.morph = morph;
      bool moves = morph && anim->weights_move(node);
      if (skin) {  // one binding a skin and mesh, made before the vertices may move out of md (it reads their count)
        std::shared_ptr<const gltf::SkinBinding>& b = skin_of[{static_cast<std::size_t>(n.skin), mi}];
        if (!b) b = gltf::bind_skin(model, acc, static_cast<std::size_t>(n.skin), md);
        d.skin = b;
        for (std::size_t j : d.skin->joints) moves = moves || anim->world_moves(j);
      }
      std::shared_ptr<const gltf::DeformBase>& base = base_of[mi];  // the vertices and targets, one copy a mesh
      if (!base) {
        auto b = std::make_shared<gltf::DeformBase>();
        if (last) {
          b->positions = std::move(md.positions);
          b->normals = std::move(md.normals);
          b->targets = std::move(md.targets);
        } else {
          b->positions = md.positions;
          b->normals = md.normals;
          b->targets = md.targets;
        }
        base = std::move(b);
      }
      d.base = base;
      skinned += skin;
      morphed += morph;
      Scene m = last ? std::move(md.mesh) : md.mesh;
      m.frames = std::make_shared<gltf::DeformFrames>(std::move(d), anim, fps, moves ? frames : 1);
      mesh = static_cast<std::uint32_t>(inst->meshes.size());
      inst->meshes.push_back(std::move(m));
    }
    inst->instances.push_back({mesh});
    instance_node.push_back(node);
    instance_skinned.push_back(skin);
  }
  if (inst->instances.empty()) throw Error(name, 0, "its scene draws no triangles");
  if (skipped_primitives) scene.warnings.push_back(name + ": " + std::to_string(skipped_primitives) + " point and line primitives skipped");
  if (unskinned) scene.warnings.push_back(name + ": " + std::to_string(unskinned) + " nodes with a skin but no JOINTS_0 drawn unskinned");
  gltf::read_camera_and_light(model, acc, *anim, in_scene, frames, fps, options.camera, scene);
  auto nodes = std::make_shared<const std::vector<std::size_t>>(std::move(instance_node));
  auto identity = std::make_shared<const std::vector<char>>(std::move(instance_skinned));
  inst->motion = std::make_shared<FunctionMotion>(frames, [anim, nodes, identity, fps](std::size_t frame, std::vector<Affine>& out) {
    std::vector<gltf::NodePose> poses;
    std::vector<Affine> world;
    anim->poses(static_cast<float>(static_cast<double>(frame) / fps), poses);
    anim->worlds(poses, world);
    out.resize(nodes->size());
    // A skinned mesh's vertices are in world space already: its node's transform is ignored.
    for (std::size_t i = 0; i < nodes->size(); ++i) out[i] = (*identity)[i] ? Affine{} : world[(*nodes)[i]];
  });
  scene.frames = std::make_shared<procedural::FunctionFrames>(frames, [](std::size_t, std::vector<Vec3>& out) { out.clear(); });
  char about[256];
  std::snprintf(about, sizeof about, "glTF: %zu nodes, %zu meshes, %zu skins, %zu animations (%zu playing), %.3g s at %g fps: %zu frames",
                model.nodes.size(), model.meshes.size(), model.skins.size(), model.animations.size(), animations.size(),
                static_cast<double>(anim->duration()), fps, frames);
  scene.about.emplace_back(about);
  for (std::string& line : describe(model, animations, skinned, morphed)) scene.about.push_back(std::move(line));
  inst->finish(scene);
  scene.instancing = std::move(inst);
  scene.sanitize_materials();
  scene.validate();
  scene.collapse_warnings();
  return scene;
}

Scene load_gltf(const std::string& path, const GltfOptions& options) {
  const std::string bytes = read_input_file(path, "glTF file");
  return load_gltf_bytes(bytes, path, fs::path(path).parent_path().string(), options);
}

}  // namespace atracer
