#include "atracer/scene/obj_loader.h"

#include <algorithm>
#include <filesystem>
#include <optional>
#include <sstream>
#include <thread>

#include "atracer/scene/obj_file.h"
#include "atracer/scene/obj_text.h"
#include "atracer/scene/streamed_frames.h"
#include "atracer/util/aligned.h"
#include "atracer/util/error.h"
#include "atracer/util/file_io.h"
#include "atracer/util/memory.h"
#include "atracer/util/parallel.h"

namespace fs = std::filesystem;

namespace atracer {
namespace {

/// The fast path's triangles as the loader's topology: each triangle's
/// usemtl line mapped to its material (0: the default), in place.
Topology topology_of_text(ObjText& t, const std::vector<int>& usemtl_ids, unsigned threads) {
  Topology out;
  out.has_texcoords = t.has_texcoords;
  out.has_normals = t.has_normals;
  parallel_chunks(t.usemtl.size(), threads, [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) {
      const std::uint32_t u = t.usemtl[i];
      const int mat = u >= 1 && u <= usemtl_ids.size() ? usemtl_ids[u - 1] : -1;
      t.usemtl[i] = static_cast<std::uint32_t>(mat + 1);
    }
  }, 65536);
  out.indices = std::move(t.indices);
  out.texcoord_indices = std::move(t.texcoord_indices);
  out.normal_indices = std::move(t.normal_indices);
  out.material_ids = std::move(t.usemtl);
  return out;
}

/// Reads one OBJ file: the fast path where it applies (obj_text.h), else
/// (or with ObjReader::tinyobjloader) tinyobjloader's.
ObjFile parse_obj(const std::string& path, ObjReader reader) {
  std::string text = read_input_file(path, "OBJ file");
  ObjFile out;
  if (reader == ObjReader::fast) {
    const unsigned threads = std::max(1u, std::thread::hardware_concurrency());
    if (std::optional<ObjText> fast = read_obj_text(text, path, threads)) {
      std::string().swap(text);
      std::vector<int> usemtl_ids;
      read_obj_materials(path, fast->material_lines, fast->material_line_numbers, out, usemtl_ids);
      out.topology = topology_of_text(*fast, usemtl_ids, threads);
      out.vertices = std::move(fast->vertices);
      out.normals = std::move(fast->normals);
      out.texcoords = std::move(fast->texcoords);
      return out;
    }
  }
  return read_obj_tinyobj(path, text);
}

/// Three floats a point, as points.
std::vector<Vec3> points_of(const std::vector<float>& xyz) {
  std::vector<Vec3> p;
  reserve_filled(p, xyz.size() / 3);
  p.resize(xyz.size() / 3);
  parallel_chunks(p.size(), std::max(1u, std::thread::hardware_concurrency()), [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) p[i] = {xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]};
  }, 65536);
  return p;
}

/// Adds tinyobjloader's warnings once each (it repeats one per `usemtl` line).
void add_warnings(Scene& scene, const std::string& file, const std::string& text) {
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) {
    if (line.empty()) continue;
    const std::string w = file + ": " + line;
    if (std::find(scene.warnings.begin(), scene.warnings.end(), w) == scene.warnings.end()) scene.warnings.push_back(w);
  }
}

/// Frame `f`'s topology; a later frame's (`first` not null) material ids
/// taken by name into `first`'s materials (an unknown name: the default
/// material, with a warning into `warnings`).
std::shared_ptr<FrameTopology> topology_of(const ObjFile& f, Topology t, const std::string& file, const ObjFile* first,
                                           std::vector<std::string>& warnings) {
  auto out = std::make_shared<FrameTopology>();
  out->vertex_count = f.vertices.size() / 3;
  out->indices = std::move(t.indices);
  out->material_ids = std::move(t.material_ids);
  out->texcoord_indices = std::move(t.texcoord_indices);
  out->normal_indices = std::move(t.normal_indices);
  out->normal_count = out->normal_indices.empty() ? 0 : f.normals.size() / 3;
  if (!out->texcoord_indices.empty()) {
    out->texcoords.resize(f.texcoords.size() / 2);
    for (std::size_t i = 0; i < out->texcoords.size(); ++i) out->texcoords[i] = {f.texcoords[2 * i], f.texcoords[2 * i + 1]};
  }
  if (first) {
    for (std::uint32_t& m : out->material_ids) {
      if (m == 0) continue;
      const std::string& name = f.materials[m - 1].name;
      std::uint32_t found = 0;
      for (std::size_t k = 0; k < first->materials.size() && !found; ++k)
        if (first->materials[k].name == name) found = static_cast<std::uint32_t>(k + 1);
      if (!found) warnings.push_back(file + ": material '" + name + "' is not one of the first frame's; using the default material");
      m = found;
    }
  }
  return out;
}

bool same_topology(const FrameTopology& a, const FrameTopology& b) {
  return a.vertex_count == b.vertex_count && a.indices == b.indices && a.material_ids == b.material_ids &&
         a.texcoord_indices == b.texcoord_indices && a.texcoords.size() == b.texcoords.size() &&
         std::equal(a.texcoords.begin(), a.texcoords.end(), b.texcoords.begin(),
                    [](Vec2 x, Vec2 y) { return x.x == y.x && x.y == y.y; }) &&
         a.normal_indices == b.normal_indices && a.normal_count == b.normal_count;
}

/// The frames after frame 0 read as they are reached (StreamedFrames): each
/// must have frame 0's topology.
std::shared_ptr<const FrameSource> streamed_frames(const std::vector<std::string>& files, ObjReader reader, ObjFile first,
                                                   const std::shared_ptr<const FrameTopology>& topology, bool keep_normals) {
  StreamedFrames::Frame f0{points_of(first.vertices), keep_normals ? points_of(first.normals) : std::vector<Vec3>{}};
  const std::size_t normal_count = keep_normals ? f0.normals.size() : 0;
  auto head = std::make_shared<const ObjFile>(std::move(first));
  return std::make_shared<StreamedFrames>(
      files.size(), normal_count, std::move(f0), [files, reader, head, topology, keep_normals](std::size_t k) {
        if (k == 0) return StreamedFrames::Frame{points_of(head->vertices), keep_normals ? points_of(head->normals) : std::vector<Vec3>{}};
        ObjFile f = parse_obj(files[k], reader);
        std::vector<std::string> warnings;  // (a streamed frame's warnings are not the loaded scene's)
        const auto own = topology_of(f, std::move(f.topology), files[k], head.get(), warnings);
        if (!same_topology(*own, *topology))
          throw Error(files[k], 0,
                      "this frame's vertices, faces, texture coordinates or normals are not the first frame's: a sequence whose "
                      "frames stream keeps the first frame's topology (--stream-frames, or frames too many to fit in memory together)");
        return StreamedFrames::Frame{points_of(f.vertices), keep_normals ? points_of(f.normals) : std::vector<Vec3>{}};
      });
}

}  // namespace

Scene load_obj_sequence(const std::vector<std::string>& files, ObjReader reader, FrameLoading loading) {
  if (files.empty()) throw Error("OBJ sequence: no files given");
  Scene scene;
  scene.name = files.front();
  ObjFile first = parse_obj(files.front(), reader);
  add_warnings(scene, files.front(), first.warnings);
  Topology topo = std::move(first.topology);
  scene.vertex_count = first.vertices.size() / 3;
  scene.indices = std::move(topo.indices);
  scene.material_ids = std::move(topo.material_ids);
  scene.texcoord_indices = std::move(topo.texcoord_indices);
  scene.normal_indices = std::move(topo.normal_indices);
  if (!scene.texcoord_indices.empty()) {
    scene.texcoords.resize(first.texcoords.size() / 2);
    for (std::size_t i = 0; i < scene.texcoords.size(); ++i) scene.texcoords[i] = {first.texcoords[2 * i], first.texcoords[2 * i + 1]};
  }
  scene.materials.emplace_back();
  const std::string base = fs::path(files.front()).parent_path().string();
  for (const auto& m : first.materials) {
    Material mat;
    mat.name = m.name;
    mat.diffuse = {m.diffuse[0], m.diffuse[1], m.diffuse[2]};
    mat.specular = {m.specular[0], m.specular[1], m.specular[2]};
    mat.shininess = m.shininess;
    mat.ior = m.ior;
    mat.opacity = m.dissolve;
    mat.illum = m.illum;
    if (!m.diffuse_texname.empty()) {
      const std::string tex_path = (fs::path(base) / m.diffuse_texname).string();
      try {
        mat.diffuse_map = std::make_shared<const Texture>(Texture::load(tex_path));
      } catch (const Error& e) {
        scene.warnings.push_back(files.front() + ": material '" + m.name + "': texture not loaded (" + e.what() +
                                 "); using its diffuse colour");
      }
    }
    scene.materials.push_back(std::move(mat));
  }

  // Every stored frame's positions stay in memory: check they fit before
  // reading the rest, else stream them (StreamedFrames: three at a time).
  const std::size_t vertices = scene.vertex_count, triangles = scene.triangle_count();
  const bool stream = stream_frames(files.size() > 1 ? loading : FrameLoading::stored,
                                    scene_memory_estimate(vertices, triangles, files.size()), scene_memory_estimate(vertices, triangles, 3),
                                    std::to_string(files.size()) + " frames of " + std::to_string(vertices) + " vertices and " +
                                        std::to_string(triangles) + " triangles",
                                    files.front());
  // A frame whose triangles are those of the frame before shares its
  // topology; any other difference (vertices, faces, coordinates, normals)
  // gives the frame its own, and the sequence Scene::topologies.
  std::vector<std::vector<Vec3>> frames, normals;
  // (One file has one topology, the scene's own: no copy of it to compare.)
  std::vector<std::shared_ptr<const FrameTopology>> topologies;
  if (files.size() > 1) {
    Topology t0;
    t0.indices = scene.indices;
    t0.material_ids = scene.material_ids;
    t0.texcoord_indices = scene.texcoord_indices;
    t0.normal_indices = scene.normal_indices;
    topologies.push_back(topology_of(first, std::move(t0), files.front(), nullptr, scene.warnings));
  }
  if (stream) {
    scene.frames = streamed_frames(files, reader, std::move(first), topologies.front(), !scene.normal_indices.empty());
    scene.sanitize_materials();
    scene.validate();
    scene.collapse_warnings();
    return scene;
  }
  frames.reserve(files.size());
  frames.push_back(points_of(first.vertices));
  normals.push_back(points_of(first.normals));
  bool changes = false;
  for (std::size_t i = 1; i < files.size(); ++i) {
    ObjFile f = parse_obj(files[i], reader);
    auto own = topology_of(f, std::move(f.topology), files[i], &first, scene.warnings);
    if (same_topology(*own, *topologies.back())) {
      topologies.push_back(topologies.back());
    } else {
      changes = true;
      topologies.push_back(std::move(own));
    }
    frames.push_back(points_of(f.vertices));
    normals.push_back(points_of(f.normals));
  }
  if (changes) {
    scene.topologies = std::move(topologies);
  } else if (scene.normal_indices.empty()) {
    normals.clear();  // as before: no normals kept for a sequence that uses none
  }
  scene.frames = std::make_shared<StoredFrames>(std::move(frames), std::move(normals));
  scene.sanitize_materials();
  scene.validate();
  scene.collapse_warnings();
  return scene;
}

}  // namespace atracer
