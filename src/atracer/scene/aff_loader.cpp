#include "atracer/scene/aff_loader.h"

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <cstdio>
#include <fstream>
#include <limits>
#include <map>
#include <sstream>

#include "atracer/core/affine.h"
#include "atracer/scene/spline.h"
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

namespace {

constexpr float kDegrees = 3.14159265358979f / 180.0f;
constexpr int kMaxIncludeDepth = 32;
constexpr int kMaxBlockDepth = 256;

class Lexer {
 public:
  explicit Lexer(std::string path) : path_(std::move(path)) {
    text_ = read_input_file(path_, "AFF file");
  }
  const std::string& path() const { return path_; }
  std::size_t line() const { return token_line_; }
  std::size_t remaining() const { return text_.size() - pos_; }

  /// Next token, or false at the end of the file. Comments (# or %) run to the end of the line.
  bool next(std::string& tok) {
    if ((++tokens_ & 0xfffff) == 0) check_interrupt(path_);
    for (;;) {
      while (pos_ < text_.size() && std::isspace(static_cast<unsigned char>(text_[pos_]))) {
        if (text_[pos_] == '\n') ++line_;
        ++pos_;
      }
      if (pos_ >= text_.size()) { token_line_ = line_; return false; }
      if (text_[pos_] == '#' || text_[pos_] == '%') {
        while (pos_ < text_.size() && text_[pos_] != '\n') ++pos_;
        continue;
      }
      break;
    }
    token_line_ = line_;
    if (text_[pos_] == '{' || text_[pos_] == '}') { tok.assign(1, text_[pos_++]); return true; }
    const std::size_t b = pos_;
    while (pos_ < text_.size() && !std::isspace(static_cast<unsigned char>(text_[pos_])) && text_[pos_] != '{' &&
           text_[pos_] != '}' && text_[pos_] != '#' && text_[pos_] != '%')
      ++pos_;
    tok.assign(text_, b, pos_ - b);
    return true;
  }
  bool peek(std::string& tok) {
    const std::size_t p = pos_, l = line_, tl = token_line_;
    const bool ok = next(tok);
    pos_ = p; line_ = l; token_line_ = tl;
    return ok;
  }
  [[noreturn]] void fail(const std::string& what) const { throw Error(path_, token_line_, what); }

  std::string word(const char* what) {
    std::string t;
    if (!next(t)) fail(std::string("unexpected end of file: expected ") + what);
    return t;
  }
  float number(const char* what) {
    const std::string t = word(what);
    char* end = nullptr;
    const float v = std::strtof(t.c_str(), &end);
    if (end == t.c_str() || *end != '\0') fail(std::string("expected ") + what + ", got " + quote_token(t));
    if (!std::isfinite(v)) {
      // 1e39 is a finite number, just not a float: say which.
      const double d = std::strtod(t.c_str(), nullptr);
      if (std::isfinite(d)) fail(std::string(what) + " " + quote_token(t) + " is beyond the single-precision range (+-3.4e38)");
      fail(std::string(what) + " " + quote_token(t) + " is not finite");
    }
    return v;
  }
  Vec3 vec3(const char* what) { const float x = number(what), y = number(what), z = number(what); return {x, y, z}; }
  long integer(const char* what) {
    const std::string t = word(what);
    char* end = nullptr;
    const long v = std::strtol(t.c_str(), &end, 10);
    if (end == t.c_str() || *end != '\0') fail(std::string("expected ") + what + " (a whole number), got " + quote_token(t));
    return v;
  }
  /// A count of items of at least `min_chars` characters each: bounded by what the file could still hold.
  std::size_t count(const char* what, std::size_t min_chars) {
    const long n = integer(what);
    if (n < 0) fail(std::string(what) + " must not be negative, got " + std::to_string(n));
    // Divided, not multiplied: n * min_chars overflows for n near 2^64 / 6 (vertices 3074457345618258603).
    if (static_cast<std::size_t>(n) > (remaining() + 1) / min_chars)
      fail(std::string(what) + " " + std::to_string(n) + " is larger than the rest of the file could hold");
    return static_cast<std::size_t>(n);
  }
  void expect(const char* tok) {
    const std::string t = word(tok);
    if (t != tok) fail(std::string("expected '") + tok + "', got " + quote_token(t));
  }
  bool next_is_number() {
    std::string t;
    if (!peek(t)) return false;
    char* end = nullptr;
    std::strtof(t.c_str(), &end);
    return end != t.c_str() && *end == '\0';
  }

 private:
  std::string path_, text_;
  std::size_t pos_ = 0, line_ = 1, token_line_ = 1, tokens_ = 0;
};

/// A keyframed transform: T(t) R(t) S(t), each track optional.
struct Animation {
  std::string where;  ///< "FILE:LINE" of the `k NAME {` block that began it, for messages.
  KbSpline<3> transl, scale;
  KbSpline<4> rot;  ///< Unit quaternions (w, x, y, z), sign-aligned key to key.
  Affine at(float t) const {
    Affine m;
    if (!transl.empty()) { const auto v = transl.evaluate(t); m = m * Affine::translate({v[0], v[1], v[2]}); }
    if (!rot.empty()) {
      auto q = rot.evaluate(t);
      const float l = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
      if (l > 0) m = m * Affine::from_quaternion(q[0] / l, q[1] / l, q[2] / l, q[3] / l);
    }
    if (!scale.empty()) { const auto v = scale.evaluate(t); m = m * Affine::scale({v[0], v[1], v[2]}); }
    return m;
  }
};

struct Node {
  int parent = -1;
  Affine local;                 ///< Static part (xs), identity for animated nodes.
  std::string animation;        ///< x NAME: keyframes NAME.
  const Animation* anim = nullptr;
  std::vector<std::pair<std::uint32_t, std::uint32_t>> ranges;  ///< Object-space vertex ranges [b, e).
  std::vector<std::pair<std::uint32_t, std::uint32_t>> normal_ranges;  ///< Object-space normal ranges [b, e).
};

Vec3 lerp(Vec3 a, Vec3 b, float s) {
  const auto t = static_cast<double>(s);
  auto mix = [t](float x, float y) { return static_cast<float>((1.0 - t) * static_cast<double>(x) + t * static_cast<double>(y)); };
  return {mix(a.x, b.x), mix(a.y, b.y), mix(a.z, b.z)};
}

/// A `tpa` triangle: per-key positions and normals of its three vertices.
struct AnimatedTriangle {
  int node = 0;                  ///< The transform it sits in.
  std::uint32_t vertex = 0;      ///< Its first vertex (3 in a row).
  std::uint32_t normal = 0;      ///< Its first normal (3 in a row).
  std::vector<float> times;      ///< Non-decreasing.
  std::vector<Vec3> pos, nrm;    ///< 3 per key.
  /// BART's viGetAnimatedTriangle: the first key before times[0], the last
  /// after the last, else linear between the keys with times[k] <= t < times[k+1].
  void at(float t, Vec3 p[3], Vec3 n[3]) const {
    std::size_t k = 0;
    float s = 0.0f;
    if (t <= times.front()) {
      k = 0;
    } else if (t >= times.back()) {
      k = times.size() - 1;
    } else {
      while (k + 1 < times.size() && !(times[k] <= t && t < times[k + 1])) ++k;
      s = (t - times[k]) / (times[k + 1] - times[k]);
    }
    for (std::size_t v = 0; v < 3; ++v) {
      p[v] = pos[3 * k + v];
      n[v] = nrm[3 * k + v];
      if (s > 0.0f) {  // (1 - s) a + s b in double: b - a of keys near +-3e38 overflows float
        p[v] = lerp(p[v], pos[3 * (k + 1) + v], s);
        n[v] = lerp(n[v], nrm[3 * (k + 1) + v], s);
      }
    }
  }
};

class AffFrames final : public FrameSource {
 public:
  AffFrames(std::vector<Vec3> object, std::vector<Vec3> object_normals, std::vector<Node> nodes,
            std::vector<AnimatedTriangle> animated, std::shared_ptr<const std::map<std::string, Animation>> anims,
            float start, float end, std::size_t frames)
      : object_(std::move(object)), object_normals_(std::move(object_normals)), nodes_(std::move(nodes)),
        animated_(std::move(animated)), anims_(std::move(anims)), start_(start), end_(end), frames_(frames) {}
  std::size_t frame_count() const override { return frames_; }
  void positions(std::size_t frame, std::vector<Vec3>& out) const override {
    const float t = aff_frame_time(start_, end_, frames_, frame);
    const std::vector<Affine> world = worlds(t);
    out.resize(object_.size());
    for (std::size_t k = 0; k < nodes_.size(); ++k)
      for (const auto& [b, e] : nodes_[k].ranges)
        for (std::uint32_t v = b; v < e; ++v) out[v] = world[k].point(object_[v]);
    for (const AnimatedTriangle& a : animated_) {
      Vec3 p[3], n[3];
      a.at(t, p, n);
      for (std::uint32_t v = 0; v < 3; ++v) out[a.vertex + v] = world[static_cast<std::size_t>(a.node)].point(p[v]);
    }
  }
  std::size_t normal_count() const override { return object_normals_.size(); }
  void normals(std::size_t frame, std::vector<Vec3>& out) const override {
    const float t = aff_frame_time(start_, end_, frames_, frame);
    const std::vector<Affine> world = worlds(t);
    out.resize(object_normals_.size());
    for (std::size_t k = 0; k < nodes_.size(); ++k)
      for (const auto& [b, e] : nodes_[k].normal_ranges)
        for (std::uint32_t v = b; v < e; ++v) out[v] = world[k].normal(object_normals_[v]);
    for (const AnimatedTriangle& a : animated_) {
      Vec3 p[3], n[3];
      a.at(t, p, n);
      for (std::uint32_t v = 0; v < 3; ++v) out[a.normal + v] = world[static_cast<std::size_t>(a.node)].normal(n[v]);
    }
  }

 private:
  std::vector<Affine> worlds(float t) const {
    std::vector<Affine> world(nodes_.size());
    for (std::size_t k = 0; k < nodes_.size(); ++k) {
      const Node& n = nodes_[k];
      const Affine local = n.anim ? n.anim->at(t) : n.local;
      world[k] = n.parent < 0 ? local : world[static_cast<std::size_t>(n.parent)] * local;
    }
    return world;
  }

  std::vector<Vec3> object_, object_normals_;
  std::vector<Node> nodes_;
  std::vector<AnimatedTriangle> animated_;
  std::shared_ptr<const std::map<std::string, Animation>> anims_;  // nodes point into it
  float start_, end_;
  std::size_t frames_;
};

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
    for (Node& n : nodes_) {
      if (n.animation.empty()) continue;
      const auto it = anims->find(n.animation);
      if (it == anims->end()) {  // BART's robots have such transforms: they stand still
        scene_.warnings.push_back(scene_.name + ": transform 'x " + n.animation + "' has no keyframes 'k " + n.animation +
                                  "'; it stays the identity");
        continue;
      }
      n.anim = &it->second;
    }
    const std::size_t frames = frames_ > 0 ? frames_ : 1;
    if (const auto cam = anims->find("camera"); cam != anims->end()) {
      for (std::size_t f = 0; f < frames; ++f) {
        const Affine m = cam->second.at(aff_frame_time(start_, end_, frames, f));
        Camera c = scene_.camera;
        c.eye = m.point({0, 0, 0});
        c.look_at = c.eye + m.vector({0, 0, -1});
        c.up = m.vector({0, 1, 0});
        // Checked here to name the keyframe block's line (Scene::validate knows only the file).
        validate_camera(c, cam->second.where + ": the camera keyframes ('k camera') at frame " + std::to_string(f));
        scene_.frame_cameras.push_back(c);
      }
    }
    scene_.vertex_count = object_.size();
    if (object_normals_.empty()) scene_.normal_indices.clear();  // no patch anywhere: every triangle is flat
    scene_.frames = std::make_shared<AffFrames>(std::move(object_), std::move(object_normals_), std::move(nodes_),
                                                std::move(animated_), anims, start_, end_, frames);
    return std::move(scene_);
  }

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
    if (kw == "s") return sphere(lex);
    if (kw == "c") return cone(lex);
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
    if (kw == "k") return keyframes(lex);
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

  /// `tpa N` + N x (time, 3 x (x y z nx ny nz)): a triangle whose vertices and
  /// normals are keyed in time, linear between keys (AnimatedTriangle::at).
  void animated_triangle(Lexer& lex) {
    const std::size_t n = lex.count("the number of keys", 38);
    if (n < 1) lex.fail("an animated triangle needs at least 1 key, got 0");
    AnimatedTriangle a;
    a.node = current_;
    for (std::size_t k = 0; k < n; ++k) {
      const float t = lex.number("a key time");
      if (!a.times.empty() && t < a.times.back())
        lex.fail("key times of an animated triangle must not decrease: " + std::to_string(t) + " after " + std::to_string(a.times.back()));
      a.times.push_back(t);
      for (int v = 0; v < 3; ++v) {
        a.pos.push_back(lex.vec3("a triangle vertex"));
        a.nrm.push_back(lex.vec3("a vertex normal"));
      }
    }
    a.vertex = add_vertices({a.pos[0], a.pos[1], a.pos[2]});
    a.normal = add_normals({a.nrm[0], a.nrm[1], a.nrm[2]});
    const std::uint32_t ni[3] = {a.normal, a.normal + 1, a.normal + 2};
    add_triangle(a.vertex, a.vertex + 1, a.vertex + 2, material_, nullptr, ni);
    animated_.push_back(std::move(a));
  }

  /// Appends a grid tessellation: `vertices` with their normals, and triangles
  /// (a, b, c) into them (relative indices); zero-area triangles are left out.
  void add_tessellated(Lexer& lex, const std::vector<Vec3>& vertices, const std::vector<Vec3>& normals,
                       const std::vector<std::uint32_t>& tris) {
    // Tessellation multiplies what a line of text makes: check the memory it will take as it grows.
    const std::size_t total = scene_.triangle_count() + tris.size() / 3;
    if (total / (1u << 20) != scene_.triangle_count() / (1u << 20) || total >= 0x3fffffffu) {
      if (total >= 0x3fffffffu) lex.fail("the tessellated spheres and cones make more than 2^30 triangles");
      require_memory(scene_memory_estimate(object_.size() + vertices.size(), total, 1),
                     "the tessellated scene (" + std::to_string(total) + " triangles so far)", lex.path() + ":" + std::to_string(lex.line()));
    }
    for (const Vec3& p : vertices) {  // named here, with the line, rather than when the frame is checked
      if (!is_finite(p)) lex.fail("the tessellated surface is not finite (its size overflows single precision)");
      if (std::fabs(p.x) > kMaxVertexCoordinate || std::fabs(p.y) > kMaxVertexCoordinate || std::fabs(p.z) > kMaxVertexCoordinate)
        lex.fail("the tessellated surface reaches beyond +-1e10, where the single-precision triangle test overflows");
    }
    const std::uint32_t base = add_vertices(vertices), nbase = add_normals(normals);
    for (std::size_t t = 0; t < tris.size(); t += 3) {
      const std::uint32_t a = tris[t], b = tris[t + 1], c = tris[t + 2];
      const std::uint32_t ni[3] = {nbase + a, nbase + b, nbase + c};
      add_triangle(base + a, base + b, base + c, material_, nullptr, ni);
    }
  }

  /// `s cx cy cz r`: a UV sphere of N segments around and N/2 rings (N =
  /// AffOptions::tessellation), one vertex at each pole, 2 N (N/2 - 1)
  /// triangles with the exact normals. r < 0 (only the inside visible): the
  /// normals point inwards.
  void sphere(Lexer& lex) {
    const Vec3 c = lex.vec3("a sphere centre");
    const float r = lex.number("a sphere radius");
    if (r == 0.0f) lex.fail("a sphere radius must not be 0");
    const float radius = std::fabs(r), side = r < 0 ? -1.0f : 1.0f;
    const unsigned segs = options_.tessellation, rings = std::max(2u, options_.tessellation / 2);
    std::vector<Vec3> v, n;
    std::vector<std::uint32_t> tris;
    constexpr float kPi = 3.14159265358979f;
    auto add = [&](Vec3 dir) { v.push_back(c + dir * radius); n.push_back(dir * side); };
    add({0, 1, 0});
    for (unsigned i = 1; i < rings; ++i) {
      const float theta = kPi * static_cast<float>(i) / static_cast<float>(rings);
      for (unsigned j = 0; j < segs; ++j) {
        const float phi = 2 * kPi * static_cast<float>(j) / static_cast<float>(segs);
        add({std::sin(theta) * std::cos(phi), std::cos(theta), -std::sin(theta) * std::sin(phi)});
      }
    }
    add({0, -1, 0});
    const std::uint32_t south = static_cast<std::uint32_t>(v.size() - 1);
    auto ring = [&](unsigned i, unsigned j) { return 1 + (i - 1) * segs + j % segs; };
    for (unsigned j = 0; j < segs; ++j) {
      tris.insert(tris.end(), {0, ring(1, j), ring(1, j + 1)});
      for (unsigned i = 1; i + 1 < rings; ++i)
        tris.insert(tris.end(), {ring(i, j), ring(i + 1, j), ring(i + 1, j + 1), ring(i, j), ring(i + 1, j + 1), ring(i, j + 1)});
      tris.insert(tris.end(), {ring(rings - 1, j), south, ring(rings - 1, j + 1)});
    }
    add_tessellated(lex, v, n, tris);
  }

  /// `c bx by bz br ax ay az ar`: a cone or cylinder from the base to the apex,
  /// without caps, as N quads around (N = AffOptions::tessellation) split in
  /// two triangles each, or N triangles where one radius is 0; normals are the
  /// exact ones of the cone's side. Both radii negative: only the inside is
  /// visible (NFF); the radii are used as positive and the normals point inwards.
  void cone(Lexer& lex) {
    const Vec3 b = lex.vec3("a cone base point");
    float rb = lex.number("a cone base radius");
    const Vec3 a = lex.vec3("a cone apex point");
    float ra = lex.number("a cone apex radius");
    float side = 1.0f;
    if (rb < 0 || ra < 0) {
      if (!(rb <= 0 && ra <= 0)) lex.fail("cone radii must have the same sign (both negative: inside visible), got " +
                                          std::to_string(rb) + " and " + std::to_string(ra));
      rb = -rb; ra = -ra; side = -1.0f;
    }
    if (rb == 0 && ra == 0) lex.fail("a cone needs a radius that is not 0");
    const Vec3 axis = a - b;
    if (!is_finite(axis)) lex.fail("the cone's axis from base to apex is longer than single precision holds");
    const auto ax = static_cast<double>(axis.x), ay = static_cast<double>(axis.y), az = static_cast<double>(axis.z);
    const double hd = std::sqrt(ax * ax + ay * ay + az * az);  // in double: the square of 1e20 overflows float
    if (!(hd > 0)) lex.fail("the cone's base and apex coincide");
    // Closer than float's smallest normal number, the axis has no direction
    // (subnormals may read as 0, and 1 / h overflows).
    if (!(hd >= static_cast<double>(std::numeric_limits<float>::min())))
    {
      char apart[32];
      std::snprintf(apart, sizeof apart, "%.3g", hd);
      lex.fail(std::string("the cone's base and apex nearly coincide (") + apart + " apart): the cone has no axis");
    }
    const float h = static_cast<float>(hd);
    const Vec3 w{static_cast<float>(ax / hd), static_cast<float>(ay / hd), static_cast<float>(az / hd)};
    const Vec3 u = normalize(cross(w, std::fabs(w.x) < 0.9f ? Vec3{1, 0, 0} : Vec3{0, 1, 0})), vv = cross(w, u);
    const unsigned segs = options_.tessellation;
    constexpr float kPi = 3.14159265358979f;
    std::vector<Vec3> v, n;
    for (unsigned j = 0; j < segs; ++j) {
      const float phi = 2 * kPi * static_cast<float>(j) / static_cast<float>(segs);
      const Vec3 radial = u * std::cos(phi) + vv * std::sin(phi);
      // radial h + w (rb - ra), scaled by 1 / max(h, |rb - ra|) before normalising (no overflow).
      const float scale = 1.0f / std::max(h, std::fabs(rb - ra));
      const Vec3 normal = normalize(radial * (h * scale) + w * ((rb - ra) * scale)) * side;
      v.push_back(b + radial * rb); n.push_back(normal);
      v.push_back(a + radial * ra); n.push_back(normal);
    }
    std::vector<std::uint32_t> tris;
    for (unsigned j = 0; j < segs; ++j) {
      const std::uint32_t b0 = 2 * j, a0 = 2 * j + 1, b1 = 2 * ((j + 1) % segs), a1 = b1 + 1;
      if (rb > 0) tris.insert(tris.end(), {b0, b1, a0});
      if (ra > 0) tris.insert(tris.end(), {b1, a1, a0});
    }
    add_tessellated(lex, v, n, tris);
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

  void keyframes(Lexer& lex) {
    const std::string name = lex.word("the name of a keyframe block");
    const std::string where = lex.path() + ":" + std::to_string(lex.line());
    lex.expect("{");
    Animation& anim = anims_[name];
    if (anim.where.empty()) anim.where = where;
    std::string t;
    for (;;) {
      if (!lex.next(t)) lex.fail("missing '}' for keyframes '" + name + "'");
      if (t == "}") return;
      const std::string what = lex.path() + ":" + std::to_string(lex.line()) + ": " + t + " keys of '" + name + "'";
      if (t == "transl" || t == "scale") {
        const std::size_t n = lex.count("the number of keys", 14);
        std::vector<KbKey<3>> keys(n);
        for (auto& k : keys) {
          k.time = lex.number("a key time");
          for (float& c : k.value) c = lex.number("a key value");
          k.tension = lex.number("a tension"); k.continuity = lex.number("a continuity"); k.bias = lex.number("a bias");
        }
        (t == "transl" ? anim.transl : anim.scale) = KbSpline<3>(std::move(keys), what);
        if ((t == "transl" ? anim.transl : anim.scale).out_of_order()) warn_order(what);
      } else if (t == "rot") {
        const std::size_t n = lex.count("the number of keys", 16);
        std::vector<KbKey<4>> keys(n);
        for (std::size_t i = 0; i < n; ++i) {
          KbKey<4>& k = keys[i];
          k.time = lex.number("a key time");
          const Vec3 axis = lex.vec3("a rotation axis");
          const float angle = lex.number("a rotation angle") * kDegrees;
          const float l = length(axis);
          const Vec3 u = l > 0 ? axis / l : Vec3{0, 1, 0};
          k.value = {std::cos(angle / 2), u.x * std::sin(angle / 2), u.y * std::sin(angle / 2), u.z * std::sin(angle / 2)};
          if (i > 0) {  // keep neighbouring quaternions in one hemisphere so the spline takes the short way
            const auto& p = keys[i - 1].value;
            if (p[0] * k.value[0] + p[1] * k.value[1] + p[2] * k.value[2] + p[3] * k.value[3] < 0)
              for (float& c : k.value) c = -c;
          }
          k.tension = lex.number("a tension"); k.continuity = lex.number("a continuity"); k.bias = lex.number("a bias");
        }
        anim.rot = KbSpline<4>(std::move(keys), what);
        if (anim.rot.out_of_order()) warn_order(what);
      } else {
        lex.fail("expected 'transl', 'rot', 'scale' or '}' in keyframes " + quote_token(name) + ", got " + quote_token(t));
      }
    }
  }

  void warn_order(const std::string& what) {
    scene_.warnings.push_back(what + ": key times go backwards; each time uses the first segment that contains it");
  }

  Scene& scene_;
  AffOptions options_;
  std::vector<Vec3> object_, object_normals_;
  std::vector<AnimatedTriangle> animated_;
  std::vector<Node> nodes_;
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

Scene load_aff(const std::string& path, const AffOptions& options) {
  if (options.tessellation < kMinTessellation || options.tessellation > kMaxTessellation)
    throw Error(path, 0, "the tessellation must be in [" + std::to_string(kMinTessellation) + ", " + std::to_string(kMaxTessellation) +
                             "] segments, got " + std::to_string(options.tessellation));
  Scene scene;
  scene.name = path;
  if (!path_exists(path)) throw Error(path, 0, "no such file");
  AffParser parser(scene, options);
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
  return out;
}

}  // namespace atracer
