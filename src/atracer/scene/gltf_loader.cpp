#include "atracer/scene/gltf_loader.h"

#include <tiny_gltf.h>

#include <algorithm>
#include <cstdio>
#include <cmath>
#include <filesystem>
#include <memory>

#include "atracer/scene/gltf_accessors.h"
#include "atracer/scene/gltf_animation.h"
#include "atracer/scene/instancing.h"
#include "atracer/scene/procedural_util.h"
#include "atracer/util/error.h"
#include "atracer/util/file_io.h"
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
/// Images are not decoded yet (textures come later): kept undecoded.
bool skip_image(tinygltf::Image*, const int, std::string*, std::string*, int, int, const unsigned char*, int, void*) { return true; }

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

/// One glTF mesh's triangle primitives as a mesh (positions, normals and
/// coordinates of frame 0; material ids into the scene's, where glTF
/// material k is k + 1).
struct MeshBuilder {
  const tinygltf::Model& model;
  const Accessors& acc;
  std::vector<std::string>& warnings;
  std::size_t skipped_primitives = 0, morphed = 0;

  Scene build(std::size_t index, std::size_t materials) {
    const tinygltf::Mesh& mesh = model.meshes[index];
    const std::string at = "meshes[" + std::to_string(index) + "]";
    Scene m;
    m.name = mesh.name.empty() ? at : mesh.name;
    std::vector<Vec3> positions, normals;
    bool any_normals = false, any_uv = false;
    for (const tinygltf::Primitive& p : mesh.primitives) any_normals = any_normals || p.attributes.count("NORMAL"), any_uv = any_uv || p.attributes.count("TEXCOORD_0");
    for (std::size_t k = 0; k < mesh.primitives.size(); ++k) {
      const tinygltf::Primitive& p = mesh.primitives[k];
      const std::string pat = at + ".primitives[" + std::to_string(k) + "]";
      if (p.mode >= 0 && p.mode <= 3) {
        ++skipped_primitives;
        continue;
      }
      if (p.mode != TINYGLTF_MODE_TRIANGLES && p.mode != TINYGLTF_MODE_TRIANGLE_STRIP && p.mode != TINYGLTF_MODE_TRIANGLE_FAN && p.mode != -1)
        acc.fail(pat + ".mode", "unknown mode " + std::to_string(p.mode));
      if (!p.targets.empty()) ++morphed;
      const auto pos = p.attributes.find("POSITION");
      if (pos == p.attributes.end()) acc.fail(pat + ".attributes", "has no POSITION");
      const std::vector<float> v = acc.floats(pos->second, 3, pat + ".attributes.POSITION");
      const std::size_t n = v.size() / 3, base = positions.size();
      if (base + n > 0xFFFFFFFEu) acc.fail(pat + ".attributes.POSITION", "more vertices than 32-bit indices number");
      for (std::size_t i = 0; i < n; ++i) positions.push_back({v[3 * i], v[3 * i + 1], v[3 * i + 2]});
      if (any_normals) {
        const auto nrm = p.attributes.find("NORMAL");
        std::vector<float> nv;
        if (nrm != p.attributes.end()) {
          nv = acc.floats(nrm->second, 3, pat + ".attributes.NORMAL");
          if (nv.size() != v.size()) acc.fail(pat + ".attributes.NORMAL", "has another count than POSITION");
        }
        for (std::size_t i = 0; i < n; ++i) normals.push_back(nv.empty() ? Vec3{0, 0, 0} : Vec3{nv[3 * i], nv[3 * i + 1], nv[3 * i + 2]});
      }
      if (any_uv) {
        const auto uv = p.attributes.find("TEXCOORD_0");
        std::vector<float> tv;
        if (uv != p.attributes.end()) {
          tv = acc.floats(uv->second, 2, pat + ".attributes.TEXCOORD_0");
          if (tv.size() != 2 * n) acc.fail(pat + ".attributes.TEXCOORD_0", "has another count than POSITION");
        }
        // glTF's (0, 0) is the image's top left; atracer's textures', as OBJ's, its bottom left.
        for (std::size_t i = 0; i < n; ++i) m.texcoords.push_back(tv.empty() ? Vec2{0, 0} : Vec2{tv[2 * i], 1 - tv[2 * i + 1]});
      }
      std::vector<std::uint32_t> idx;
      if (p.indices >= 0) {
        idx = acc.integers(p.indices, 1, pat + ".indices");
        for (std::size_t i = 0; i < idx.size(); ++i)
          if (idx[i] >= n)
            acc.fail("accessors[" + std::to_string(p.indices) + "]", "index " + std::to_string(idx[i]) + " (element " + std::to_string(i) +
                                                                         ") is beyond the " + std::to_string(n) + " vertices of " + pat);
      } else {
        idx.resize(n);
        for (std::size_t i = 0; i < n; ++i) idx[i] = static_cast<std::uint32_t>(i);
      }
      if (p.material < -1 || (p.material >= 0 && static_cast<std::size_t>(p.material) >= materials - 1))
        acc.fail(pat + ".material", "material " + std::to_string(p.material) + " does not exist");
      const auto material = static_cast<std::uint32_t>(p.material + 1);
      auto tri = [&](std::uint32_t a, std::uint32_t b, std::uint32_t c) {
        for (std::uint32_t x : {a, b, c}) m.indices.push_back(static_cast<std::uint32_t>(base) + x);
        m.material_ids.push_back(material);
      };
      if (p.mode == TINYGLTF_MODE_TRIANGLE_STRIP) {
        for (std::size_t i = 2; i < idx.size(); ++i)
          if (i % 2 == 0) tri(idx[i - 2], idx[i - 1], idx[i]);
          else tri(idx[i - 1], idx[i - 2], idx[i]);  // every other triangle turned, as the spec says
      } else if (p.mode == TINYGLTF_MODE_TRIANGLE_FAN) {
        for (std::size_t i = 2; i < idx.size(); ++i) tri(idx[i - 1], idx[i], idx[0]);
      } else {
        if (idx.size() % 3 != 0) acc.fail(pat + ".indices", std::to_string(idx.size()) + " indices are not whole triangles");
        for (std::size_t i = 0; i + 2 < idx.size(); i += 3) tri(idx[i], idx[i + 1], idx[i + 2]);
      }
    }
    m.vertex_count = positions.size();
    if (any_normals) {
      m.normal_indices = m.indices;
      m.frames = std::make_shared<StoredFrames>(std::vector<std::vector<Vec3>>{std::move(positions)}, std::vector<std::vector<Vec3>>{std::move(normals)});
    } else {
      m.frames = std::make_shared<StoredFrames>(std::vector<std::vector<Vec3>>{std::move(positions)});
    }
    if (any_uv) m.texcoord_indices = m.indices;
    return m;
  }
};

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
  for (std::size_t i = 0; i < n; ++i) {  // with one parent each, a walk up longer than n nodes is a cycle
    std::size_t steps = 0;
    for (int p = parent[i]; p != -1; p = parent[static_cast<std::size_t>(p)])
      if (++steps > n) acc.fail("nodes[" + std::to_string(i) + "]", "is its own ancestor (the node graph has a cycle)");
  }
  return parent;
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
  loader.SetImageLoader(skip_image, nullptr);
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
  // Materials: 0 the default, glTF material k as k + 1.
  scene.materials.emplace_back();
  bool textures = false;
  for (std::size_t k = 0; k < model.materials.size(); ++k) {
    const tinygltf::Material& g = model.materials[k];
    Material m;
    m.name = g.name.empty() ? "materials[" + std::to_string(k) + "]" : g.name;
    const std::vector<double>& c = g.pbrMetallicRoughness.baseColorFactor;
    if (c.size() >= 3) m.diffuse = {static_cast<float>(c[0]), static_cast<float>(c[1]), static_cast<float>(c[2])};
    if (g.emissiveFactor.size() == 3)
      m.emission = {static_cast<float>(g.emissiveFactor[0]), static_cast<float>(g.emissiveFactor[1]), static_cast<float>(g.emissiveFactor[2])};
    textures = textures || g.pbrMetallicRoughness.baseColorTexture.index >= 0;
    scene.materials.push_back(m);
  }
  // The instances: every node of the scene's tree that draws a mesh (depth first).
  auto inst = std::make_shared<Instancing>();
  inst->soupless = true;
  std::vector<int> mesh_of(model.meshes.size(), -1);
  std::vector<std::size_t> instance_node;
  MeshBuilder builder{model, acc, scene.warnings};
  std::size_t skinned = 0;
  std::vector<int> stack(roots.rbegin(), roots.rend());
  while (!stack.empty()) {
    const auto node = static_cast<std::size_t>(stack.back());
    stack.pop_back();
    const tinygltf::Node& n = model.nodes[node];
    for (auto c = n.children.rbegin(); c != n.children.rend(); ++c) stack.push_back(*c);
    if (n.mesh < 0) continue;
    if (static_cast<std::size_t>(n.mesh) >= model.meshes.size())
      acc.fail("nodes[" + std::to_string(node) + "].mesh", "mesh " + std::to_string(n.mesh) + " does not exist");
    skinned += n.skin >= 0;
    int& m = mesh_of[static_cast<std::size_t>(n.mesh)];
    if (m == -1) {
      Scene mesh = builder.build(static_cast<std::size_t>(n.mesh), scene.materials.size());
      if (mesh.indices.empty()) {
        m = -2;  // no triangles
        continue;
      }
      // Its material ids index the scene's materials (a scene of instances
      // alone; Scene::validate checks them there): no copy a mesh.
      m = static_cast<int>(inst->meshes.size());
      inst->meshes.push_back(std::move(mesh));
    }
    if (m < 0) continue;
    inst->instances.push_back({static_cast<std::uint32_t>(m)});
    instance_node.push_back(node);
  }
  if (inst->instances.empty()) throw Error(name, 0, "its scene draws no triangles");
  if (builder.skipped_primitives) scene.warnings.push_back(name + ": " + std::to_string(builder.skipped_primitives) + " point and line primitives skipped");
  if (textures) scene.warnings.push_back(name + ": base colour textures are not read yet (the materials' colours are used)");
  if (skinned) scene.warnings.push_back(name + ": " + std::to_string(skinned) + " skinned nodes drawn in their bind pose (skins are not applied yet)");
  if (builder.morphed) scene.warnings.push_back(name + ": morph targets are not applied yet (" + std::to_string(builder.morphed) + " primitives)");
  if (!model.cameras.empty()) scene.warnings.push_back(name + ": its cameras are not read yet (the automatic camera is used)");
  // Animation: every animation at once; frame k at k / fps.
  std::vector<std::size_t> animations(model.animations.size());
  for (std::size_t a = 0; a < animations.size(); ++a) animations[a] = a;
  std::size_t weight_channels = 0;
  auto anim = std::make_shared<gltf::NodeAnimation>(model, acc, animations, weight_channels);
  if (weight_channels) scene.warnings.push_back(name + ": " + std::to_string(weight_channels) + " morph-weight channels are not applied yet");
  const double frames_d = std::floor(static_cast<double>(anim->duration()) * options.fps) + 1;
  if (!(frames_d <= 1e6)) acc.fail("animations", "a duration of " + std::to_string(anim->duration()) + " s is more than a million frames");
  const auto frames = static_cast<std::size_t>(frames_d);
  const double fps = options.fps;
  auto parents = std::make_shared<const std::vector<int>>(parent);
  auto nodes = std::make_shared<const std::vector<std::size_t>>(std::move(instance_node));
  inst->motion = std::make_shared<FunctionMotion>(frames, [anim, parents, nodes, fps](std::size_t frame, std::vector<Affine>& out) {
    std::vector<gltf::NodePose> poses;
    anim->poses(static_cast<float>(static_cast<double>(frame) / fps), poses);
    // Each node's world transform, its ancestors' first (memoised up the parent chain).
    std::vector<Affine> world(poses.size());
    std::vector<char> done(poses.size(), 0);
    auto world_of = [&](std::size_t n) {
      std::vector<std::size_t> chain;
      for (std::size_t k = n; !done[k]; k = static_cast<std::size_t>((*parents)[k])) {
        chain.push_back(k);
        if ((*parents)[k] < 0) break;
      }
      for (auto it = chain.rbegin(); it != chain.rend(); ++it) {
        const int p = (*parents)[*it];
        world[*it] = p < 0 ? poses[*it].local() : world[static_cast<std::size_t>(p)] * poses[*it].local();
        done[*it] = 1;
      }
      return world[n];
    };
    out.resize(nodes->size());
    for (std::size_t i = 0; i < nodes->size(); ++i) out[i] = world_of((*nodes)[i]);
  });
  scene.frames = std::make_shared<procedural::FunctionFrames>(frames, [](std::size_t, std::vector<Vec3>& out) { out.clear(); });
  char about[256];
  std::snprintf(about, sizeof about, "glTF: %zu nodes, %zu meshes, %zu skins, %zu animations, %.3g s at %g fps: %zu frames", model.nodes.size(),
                model.meshes.size(), model.skins.size(), model.animations.size(), static_cast<double>(anim->duration()), fps, frames);
  scene.about.emplace_back(about);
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
