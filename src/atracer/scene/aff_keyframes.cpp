// The animation of AFF scenes (aff_keyframes.h): keyframe blocks read into
// splines, their transforms, animated triangles between keys, and the frames.
#include "atracer/scene/aff_keyframes.h"

#include <cmath>

#include "atracer/scene/aff_lexer.h"
#include "atracer/scene/aff_loader.h"
#include "atracer/util/parse.h"

namespace atracer::aff {
namespace {

Vec3 lerp(Vec3 a, Vec3 b, float s) {
  const auto t = static_cast<double>(s);
  auto mix = [t](float x, float y) { return static_cast<float>((1.0 - t) * static_cast<double>(x) + t * static_cast<double>(y)); };
  return {mix(a.x, b.x), mix(a.y, b.y), mix(a.z, b.z)};
}

void warn_order(std::vector<std::string>& warnings, const std::string& what) {
  warnings.push_back(what + ": key times go backwards; each time uses the first segment that contains it");
}

}  // namespace

Affine Animation::at(float t) const {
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

void AnimatedTriangle::at(float t, Vec3 p[3], Vec3 n[3]) const {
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

void read_keyframes(Lexer& lex, std::map<std::string, Animation>& anims, std::vector<std::string>& warnings) {
  const std::string name = lex.word("the name of a keyframe block");
  const std::string where = lex.path() + ":" + std::to_string(lex.line());
  lex.expect("{");
  Animation& anim = anims[name];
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
      if ((t == "transl" ? anim.transl : anim.scale).out_of_order()) warn_order(warnings, what);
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
      if (anim.rot.out_of_order()) warn_order(warnings, what);
    } else {
      lex.fail("expected 'transl', 'rot', 'scale' or '}' in keyframes " + quote_token(name) + ", got " + quote_token(t));
    }
  }
}

AnimatedTriangle read_animated_triangle(Lexer& lex, int node) {
  const std::size_t n = lex.count("the number of keys", 38);
  if (n < 1) lex.fail("an animated triangle needs at least 1 key, got 0");
  AnimatedTriangle a;
  a.node = node;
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
  return a;
}

void link_animations(std::vector<Node>& nodes, const std::map<std::string, Animation>& anims, const std::string& scene,
                     std::vector<std::string>& warnings) {
  for (Node& n : nodes) {
    if (n.animation.empty()) continue;
    const auto it = anims.find(n.animation);
    if (it == anims.end()) {  // BART's robots have such transforms: they stand still
      warnings.push_back(scene + ": transform 'x " + n.animation + "' has no keyframes 'k " + n.animation +
                         "'; it stays the identity");
      continue;
    }
    n.anim = &it->second;
  }
}

void keyframed_cameras(const std::map<std::string, Animation>& anims, const Camera& base, float start, float end,
                       std::size_t frames, std::vector<Camera>& out) {
  const auto cam = anims.find("camera");
  if (cam == anims.end()) return;
  for (std::size_t f = 0; f < frames; ++f) {
    const Affine m = cam->second.at(aff_frame_time(start, end, frames, f));
    Camera c = base;
    c.eye = m.point({0, 0, 0});
    c.look_at = c.eye + m.vector({0, 0, -1});
    c.up = m.vector({0, 1, 0});
    // Checked here to name the keyframe block's line (Scene::validate knows only the file).
    validate_camera(c, cam->second.where + ": the camera keyframes ('k camera') at frame " + std::to_string(f));
    out.push_back(c);
  }
}

float AffFrames::time(std::size_t frame) const { return aff_frame_time(start_, end_, frames_, frame); }

void AffFrames::positions(std::size_t frame, std::vector<Vec3>& out) const {
  const float t = time(frame);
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

void AffFrames::normals(std::size_t frame, std::vector<Vec3>& out) const {
  const float t = time(frame);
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

std::vector<Affine> AffFrames::worlds(float t) const {
  std::vector<Affine> world(nodes_.size());
  for (std::size_t k = 0; k < nodes_.size(); ++k) {
    const Node& n = nodes_[k];
    const Affine local = n.anim ? n.anim->at(t) : n.local;
    world[k] = n.parent < 0 ? local : world[static_cast<std::size_t>(n.parent)] * local;
  }
  return world;
}

}  // namespace atracer::aff
