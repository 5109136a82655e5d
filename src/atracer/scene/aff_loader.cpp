// BART's AFF scenes (aff_loader.h): the parser of keywords, includes and
// blocks that builds the Scene. Its tokens are aff_lexer.cpp's, the
// animation aff_keyframes.cpp's, the spheres and cones aff_tessellation.cpp's.
#include "atracer/scene/aff_loader.h"

#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "atracer/core/affine.h"
#include "atracer/scene/aff_instances.h"
#include "atracer/scene/aff_keyframes.h"
#include "atracer/scene/aff_lexer.h"
#include "atracer/scene/aff_tessellation.h"
#include "atracer/util/error.h"
#include "atracer/util/file_io.h"
#include "atracer/util/fs.h"
#include "atracer/util/memory.h"
#include "atracer/util/parse.h"

namespace fs = std::filesystem;

namespace atracer {

float aff_frame_time(float start, float end, std::size_t frames, std::size_t frame) {
  if (frames <= 1) return start;
  return start + (end - start) * static_cast<float>(frame) / static_cast<float>(frames - 1);
}

namespace aff {
namespace {

constexpr int kMaxIncludeDepth = 32;
constexpr int kMaxBlockDepth = 256;

class AffParser {
 public:
  AffParser(Scene& scene, const AffOptions& options) : scene_(scene), options_(options) {
    scene_.materials.emplace_back();
    scene_.texcoords.push_back({0, 0});  // index 0: the coordinate of untextured triangles
    nodes_.emplace_back();
  }

  void parse_file(const std::string& path, const Lexer* from) {
    const std::string key = canonical_or_self(path).string();
    for (const auto& open : include_stack_)
      if (open == key) from->fail("include cycle: '" + path + "' includes itself (directly or through others)");
    if (include_stack_.size() >= kMaxIncludeDepth) from->fail("includes nested deeper than " + std::to_string(kMaxIncludeDepth));
    if (from && !path_exists(path)) from->fail("included file '" + path + "' does not exist");
    if (from && !is_regular_file_path(path))
      from->fail("included file '" + path + "' is " + describe_path_type(path) + ", not an AFF file");
    include_stack_.push_back(key);
    Lexer lex(path);
    statements(lex, false, 0);
    include_stack_.pop_back();
  }

  Scene finish() {
    auto anims = std::make_shared<std::map<std::string, Animation>>(std::move(anims_));
    link_animations(nodes_, *anims, scene_.name, scene_.warnings);
    const std::size_t frames = frames_ > 0 ? frames_ : 1;
    keyframed_cameras(*anims, scene_.camera, start_, end_, frames, scene_.frame_cameras);
    scene_.vertex_count = object_.size();
    if (object_normals_.empty()) scene_.normal_indices.clear();  // no patch anywhere: every triangle is flat
    frames_source_ = std::make_shared<AffFrames>(std::move(object_), std::move(object_normals_), std::move(nodes_),
                                                 std::move(animated_), anims, start_, end_, frames);
    scene_.frames = frames_source_;
    return std::move(scene_);
  }

  /// After finish: the frames, and the transform node of each triangle (aff_instances).
  const std::shared_ptr<const AffFrames>& frames() const { return frames_source_; }
  const std::vector<std::uint32_t>& triangle_nodes() const { return triangle_node_; }

 private:
  void statements(Lexer& lex, bool in_block, std::size_t open_line) {
    const std::uint32_t saved_material = material_;
    std::string tok;
    for (;;) {
      if (!lex.next(tok)) {
        if (in_block) throw Error(lex.path(), lex.line(), "missing '}' for the block opened at line " + std::to_string(open_line));
        return;
      }
      if (tok == "}") {
        if (!in_block) lex.fail("'}' without a matching '{'");
        material_ = saved_material;
        return;
      }
      statement(lex, tok);
    }
  }

  void block(Lexer& lex) {
    lex.expect("{");
    if (++block_depth_ > kMaxBlockDepth) lex.fail("blocks nested deeper than " + std::to_string(kMaxBlockDepth));
    statements(lex, true, lex.line());
    --block_depth_;
  }

  void statement(Lexer& lex, const std::string& kw) {
    if (kw == "v") return view(lex);
    if (kw == "b" || kw == "am") { lex.vec3("a colour"); return; }
    if (kw == "l") {
      const Vec3 p = lex.vec3("a light position");
      Vec3 c{1, 1, 1};
      if (lex.next_is_number()) c = lex.vec3("a light colour");
      if (!scene_.has_light) { scene_.light.position = p; scene_.has_light = true; }
      ++lights_;
      return;
    }
    if (kw == "f") {
      Material m;
      const Vec3 rgb = lex.vec3("a colour");
      const float kd = lex.number("Kd"), ks = lex.number("Ks"), shine = lex.number("a Phong exponent");
      const float t = lex.number("a transmittance"), ior = lex.number("an index of refraction");
      m.name = "f@" + lex.path() + ":" + std::to_string(lex.line());
      m.diffuse = rgb * kd; m.specular = Vec3{ks, ks, ks}; m.shininess = shine; m.opacity = 1 - t; m.ior = ior;
      return add_material(m);
    }
    if (kw == "fm") {
      Material m;
      lex.vec3("an ambient colour");
      m.diffuse = lex.vec3("a diffuse colour");
      m.specular = lex.vec3("a specular colour");
      m.shininess = lex.number("a Phong exponent");
      m.opacity = 1 - lex.number("a transmittance");
      m.ior = lex.number("an index of refraction");
      m.name = "fm@" + lex.path() + ":" + std::to_string(lex.line());
      return add_material(m);
    }
    if (kw == "p") return polygon(lex, false);
    if (kw == "pp") return polygon(lex, true);
    if (kw == "tt") return textured_triangle(lex, false);
    if (kw == "ttp") return textured_triangle(lex, true);
    if (kw == "tpa") return animated_triangle(lex);
    if (kw == "s") return add_tessellated(lex, read_sphere(lex, options_.tessellation));
    if (kw == "c") return add_tessellated(lex, read_cone(lex, options_.tessellation));
    if (kw == "m") return mesh(lex);
    if (kw == "xs") {
      const Vec3 s = lex.vec3("a scale"), axis = lex.vec3("a rotation axis");
      const float angle = lex.number("a rotation angle");
      const Vec3 t = lex.vec3("a translation");
      return with_node(lex, Affine::translate(t) * Affine::rotate(axis, angle * kDegrees) * Affine::scale(s), "");
    }
    if (kw == "x") {
      const std::string name = lex.word("the name of an animated transform");
      if (name == "{") lex.fail("expected the name of an animated transform before '{'");
      return with_node(lex, Affine{}, name);
    }
    if (kw == "i") {
      lex.integer("an include detail level");
      const std::string file = lex.word("an include file name");
      return parse_file((fs::path(lex.path()).parent_path() / file).string(), &lex);
    }
    if (kw == "a") {
      start_ = lex.number("the animation start time");
      end_ = lex.number("the animation end time");
      const long frames = lex.integer("the number of frames");
      if (frames < 1 || frames > 1000000) lex.fail("the number of frames must be in [1, 1000000], got " + std::to_string(frames));
      frames_ = static_cast<std::size_t>(frames);
      return;
    }
    if (kw == "k") return read_keyframes(lex, anims_, scene_.warnings);
    if (kw == "tpp" || kw == "tp")
      lex.fail("unknown keyword '" + kw + "' (BART's textured and animated triangles are 'tt', 'ttp' and 'tpa'; its parser defines no '" +
               kw + "')");
    lex.fail("unknown keyword " + quote_token(kw));
  }

  void view(Lexer& lex) {
    const std::size_t line = lex.line();
    std::string t;
    while (lex.peek(t)) {
      if (t == "from") { lex.next(t); scene_.camera.eye = lex.vec3("the eye position"); }
      else if (t == "at") { lex.next(t); scene_.camera.look_at = lex.vec3("the look-at point"); }
      else if (t == "up") { lex.next(t); scene_.camera.up = lex.vec3("the up vector"); }
      else if (t == "angle") { lex.next(t); scene_.camera.fov_y = lex.number("the field of view"); }
      else if (t == "hither") { lex.next(t); lex.number("the hither distance"); }
      else if (t == "resolution") { lex.next(t); lex.integer("the x resolution"); lex.integer("the y resolution"); }
      else break;
    }
    scene_.has_camera = true;
    // Checked here so that the message names the `v` statement's line.
    try {
      validate_camera(scene_.camera, "camera");
    } catch (const Error& e) {
      throw Error(lex.path(), line, e.what());
    }
  }

  void add_material(const Material& m) {
    scene_.materials.push_back(m);
    material_ = static_cast<std::uint32_t>(scene_.materials.size() - 1);
  }

  void with_node(Lexer& lex, const Affine& local, const std::string& animation) {
    Node n;
    n.parent = current_;
    n.local = local;
    n.animation = animation;
    nodes_.push_back(std::move(n));
    const int saved = current_;
    current_ = static_cast<int>(nodes_.size() - 1);
    block(lex);
    current_ = saved;
  }

  /// Appends `items` to `store`, recording them in the current node's
  /// `ranges` (merged with the last range when contiguous); returns the index
  /// of the first.
  std::uint32_t append_to_node(std::vector<Vec3>& store, std::vector<std::pair<std::uint32_t, std::uint32_t>> Node::*ranges,
                               const std::vector<Vec3>& items) {
    const auto base = static_cast<std::uint32_t>(store.size());
    store.insert(store.end(), items.begin(), items.end());
    auto& r = nodes_[static_cast<std::size_t>(current_)].*ranges;
    const auto end = static_cast<std::uint32_t>(store.size());
    if (!r.empty() && r.back().second == base) r.back().second = end;
    else r.emplace_back(base, end);
    return base;
  }
  /// Object-space vertices (normals) of the current node; returns the index of the first.
  std::uint32_t add_vertices(const std::vector<Vec3>& v) { return append_to_node(object_, &Node::ranges, v); }
  std::uint32_t add_normals(const std::vector<Vec3>& n) { return append_to_node(object_normals_, &Node::normal_ranges, n); }

  void add_triangle(std::uint32_t a, std::uint32_t b, std::uint32_t c, std::uint32_t material, const std::uint32_t* uv,
                    const std::uint32_t* normals = nullptr) {
    scene_.indices.insert(scene_.indices.end(), {a, b, c});
    triangle_node_.push_back(static_cast<std::uint32_t>(current_));
    scene_.material_ids.push_back(material);
    for (int k = 0; k < 3; ++k) scene_.texcoord_indices.push_back(uv ? uv[k] : 0u);
    for (int k = 0; k < 3; ++k) scene_.normal_indices.push_back(normals ? normals[k] : kInvalidId);
  }

  /// `p n` + n vertices, `pp n` + n (vertex, normal) pairs: a fan of triangles.
  void polygon(Lexer& lex, bool with_normals) {
    const std::size_t n = lex.count("the number of polygon vertices", with_normals ? 12 : 6);
    if (n < 3) lex.fail("a polygon needs at least 3 vertices, got " + std::to_string(n));
    std::vector<Vec3> v(n), nv(with_normals ? n : 0);
    for (std::size_t i = 0; i < n; ++i) {
      v[i] = lex.vec3("a polygon vertex");
      if (with_normals) nv[i] = lex.vec3("a vertex normal");
    }
    const std::uint32_t base = add_vertices(v);
    const std::uint32_t nbase = with_normals ? add_normals(nv) : 0;
    for (std::uint32_t k = 1; k + 1 < n; ++k) {
      const std::uint32_t ni[3] = {nbase, nbase + k, nbase + k + 1};
      add_triangle(base, base + k, base + k + 1, material_, nullptr, with_normals ? ni : nullptr);
    }
  }

  /// `tt TEX` + 3 x (x y z u v); `ttp TEX` + 3 x (x y z nx ny nz u v). The
  /// texture (u, v repeat) modulates the current material, like mesh textures.
  void textured_triangle(Lexer& lex, bool with_normals) {
    const std::string texture = lex.word("a texture file name");
    if (texture == "{" || texture == "}") lex.fail("expected a texture file name, got '" + texture + "'");
    std::vector<Vec3> v(3), nv(3);
    std::uint32_t uv[3];
    for (int k = 0; k < 3; ++k) {
      v[static_cast<std::size_t>(k)] = lex.vec3("a triangle vertex");
      if (with_normals) nv[static_cast<std::size_t>(k)] = lex.vec3("a vertex normal");
      const float u = lex.number("a texture coordinate"), w = lex.number("a texture coordinate");
      uv[k] = static_cast<std::uint32_t>(scene_.texcoords.size());
      scene_.texcoords.push_back({u, w});
    }
    const std::uint32_t material = textured(lex, material_, texture);
    const std::uint32_t base = add_vertices(v);
    if (!with_normals) return add_triangle(base, base + 1, base + 2, material, uv);
    const std::uint32_t nbase = add_normals(nv);
    const std::uint32_t ni[3] = {nbase, nbase + 1, nbase + 2};
    add_triangle(base, base + 1, base + 2, material, uv, ni);
  }

  /// `tpa`: an animated triangle (read_animated_triangle) in the current transform.
  void animated_triangle(Lexer& lex) {
    AnimatedTriangle a = read_animated_triangle(lex, current_);
    a.vertex = add_vertices({a.pos[0], a.pos[1], a.pos[2]});
    a.normal = add_normals({a.nrm[0], a.nrm[1], a.nrm[2]});
    const std::uint32_t ni[3] = {a.normal, a.normal + 1, a.normal + 2};
    a.triangle = static_cast<std::uint32_t>(scene_.triangle_count());
    add_triangle(a.vertex, a.vertex + 1, a.vertex + 2, material_, nullptr, ni);
    animated_.push_back(std::move(a));
  }

  /// Appends a grid tessellation: its vertices with their normals, and its
  /// triangles into them, after check_tessellated.
  void add_tessellated(Lexer& lex, const Tessellated& t) {
    check_tessellated(lex, t, object_.size(), scene_.triangle_count());
    const std::uint32_t base = add_vertices(t.vertices), nbase = add_normals(t.normals);
    for (std::size_t k = 0; k < t.triangles.size(); k += 3) {
      const std::uint32_t a = t.triangles[k], b = t.triangles[k + 1], c = t.triangles[k + 2];
      const std::uint32_t ni[3] = {nbase + a, nbase + b, nbase + c};
      add_triangle(base + a, base + b, base + c, material_, nullptr, ni);
    }
  }

  void mesh(Lexer& lex) {
    std::vector<Vec3> verts, mesh_normals;
    std::size_t normals = 0, uvs = 0, uv_base = 0;
    bool have_vertices = false, have_triangles = false;
    std::uint32_t material = material_;
    std::string t;
    while (lex.peek(t) && (t == "vertices" || t == "normals" || t == "texturecoords" || t == "triangles")) {
      lex.next(t);
      if (t == "vertices") {
        verts.resize(lex.count("the number of vertices", 6));
        for (Vec3& v : verts) v = lex.vec3("a mesh vertex");
        have_vertices = true;
      } else if (t == "normals") {
        normals = lex.count("the number of normals", 6);
        mesh_normals.resize(normals);
        for (Vec3& nv : mesh_normals) nv = lex.vec3("a mesh normal");
      } else if (t == "texturecoords") {
        uvs = lex.count("the number of texture coordinates", 4);
        // 'texturecoords 0' may stand without a texture name: the mesh is then untextured.
        std::string next_tok;
        const bool named = !(uvs == 0 && (!lex.peek(next_tok) || next_tok == "vertices" || next_tok == "normals" ||
                                          next_tok == "texturecoords" || next_tok == "triangles" || next_tok == "}"));
        if (!named) continue;
        const std::string texture = lex.word("a texture file name");
        uv_base = scene_.texcoords.size();
        for (std::size_t i = 0; i < uvs; ++i) {
          const float u = lex.number("a texture coordinate"), v = lex.number("a texture coordinate");
          scene_.texcoords.push_back({u, v});
        }
        material = textured(lex, material_, texture);
      } else {
        if (!have_vertices) lex.fail("mesh triangles before its vertices");
        const std::size_t n = lex.count("the number of triangles", 6);
        const std::uint32_t base = add_vertices(verts);
        const std::uint32_t nbase = normals ? add_normals(mesh_normals) : 0;
        for (std::size_t i = 0; i < n; ++i) {
          std::uint32_t v[3], uv[3], ni[3];
          for (std::uint32_t& x : v) x = index(lex, verts.size(), "a vertex index");
          if (normals) for (std::uint32_t& x : ni) x = nbase + index(lex, normals, "a normal index");
          if (uvs) for (std::uint32_t& x : uv) x = static_cast<std::uint32_t>(uv_base) + index(lex, uvs, "a texture-coordinate index");
          add_triangle(base + v[0], base + v[1], base + v[2], material, uvs ? uv : nullptr, normals ? ni : nullptr);
        }
        have_triangles = true;
      }
    }
    if (!have_vertices || !have_triangles) lex.fail("a mesh needs 'vertices' and 'triangles'");
  }

  static std::uint32_t index(Lexer& lex, std::size_t limit, const char* what) {
    const long i = lex.integer(what);
    if (i < 0 || static_cast<std::size_t>(i) >= limit)
      lex.fail(std::string(what) + " " + std::to_string(i) + " is out of range (the mesh has " + std::to_string(limit) + ")");
    return static_cast<std::uint32_t>(i);
  }

  /// The current material with a texture, loaded once per file; a missing or bad texture is a warning.
  std::uint32_t textured(Lexer& lex, std::uint32_t material, const std::string& name) {
    const auto key = std::make_pair(material, name);
    if (const auto it = textured_.find(key); it != textured_.end()) return it->second;
    std::shared_ptr<const Texture> tex;
    if (const auto it = textures_.find(name); it != textures_.end()) {
      tex = it->second;
    } else {
      const fs::path dir = fs::path(lex.path()).parent_path();
      std::string found;
      for (const fs::path& p : {dir / name, dir / ".." / "TextureFiles" / name, dir / "TextureFiles" / name})
        if (path_exists(p)) { found = p.string(); break; }
      try {
        if (found.empty()) throw Error(name, 0, "not found next to the scene or in TextureFiles/");
        tex = std::make_shared<const Texture>(Texture::load(found));
      } catch (const Error& e) {
        scene_.warnings.push_back(lex.path() + ":" + std::to_string(lex.line()) + ": texture '" + name +
                                  "' not loaded (" + e.what() + "); using the material's colour");
      }
      textures_[name] = tex;
    }
    if (!tex) return textured_[key] = material;
    Material m = scene_.materials[material];
    m.diffuse_map = tex;
    m.name += " + " + name;
    scene_.materials.push_back(m);
    return textured_[key] = static_cast<std::uint32_t>(scene_.materials.size() - 1);
  }

  Scene& scene_;
  AffOptions options_;
  std::vector<Vec3> object_, object_normals_;
  std::vector<AnimatedTriangle> animated_;
  std::vector<Node> nodes_;
  std::vector<std::uint32_t> triangle_node_;  // per triangle: the node it was read in
  std::shared_ptr<const AffFrames> frames_source_;
  std::map<std::string, Animation> anims_;
  std::map<std::string, std::shared_ptr<const Texture>> textures_;
  std::map<std::pair<std::uint32_t, std::string>, std::uint32_t> textured_;
  std::vector<std::string> include_stack_;
  int current_ = 0, block_depth_ = 0;
  std::uint32_t material_ = 0;
  std::size_t lights_ = 0, frames_ = 0;
  float start_ = 0, end_ = 0;
};

}  // namespace
}  // namespace aff

Scene load_aff(const std::string& path, const AffOptions& options) {
  if (options.tessellation < kMinTessellation || options.tessellation > kMaxTessellation)
    throw Error(path, 0, "the tessellation must be in [" + std::to_string(kMinTessellation) + ", " + std::to_string(kMaxTessellation) +
                             "] segments, got " + std::to_string(options.tessellation));
  Scene scene;
  scene.name = path;
  if (!path_exists(path)) throw Error(path, 0, "no such file");
  aff::AffParser parser(scene, options);
  parser.parse_file(path, nullptr);
  Scene out = parser.finish();
  // Like every other loader: the scene and its structure must fit (the text is read already).
  require_memory(scene_memory_estimate(out.vertex_count, out.triangle_count(), 1),
                 "a scene of " + std::to_string(out.vertex_count) + " vertices and " + std::to_string(out.triangle_count()) +
                     " triangles",
                 path);
  out.sanitize_materials();
  out.validate();
  out.collapse_warnings();
  out.instancing = aff::aff_instances(out, parser.frames(), parser.triangle_nodes());
  return out;
}

}  // namespace atracer