#include "atracer/scene/gltf_animation.h"

#include <tiny_gltf.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "atracer/core/quaternion.h"
#include "atracer/util/error.h"
#include "atracer/util/memory.h"
#include "atracer/util/parse.h"

namespace atracer::gltf {
namespace {

std::string seconds(float t) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.9g s", static_cast<double>(t));
  return buf;
}

}  // namespace

Affine NodePose::local() const {
  if (has_matrix) return matrix;
  // A scale of 0 (a common way to hide a node) kept invertible: 1e-6 of the
  // sign it has, so the two levels can still take rays into the node.
  auto kept = [](float v) { return std::fabs(v) >= 1e-6f ? v : std::signbit(v) ? -1e-6f : 1e-6f; };
  return Affine::translate({t[0], t[1], t[2]}) * Affine::from_quaternion(r[3], r[0], r[1], r[2]) * Affine::scale({kept(s[0]), kept(s[1]), kept(s[2])});
}

void Channel::apply(float t, NodePose& pose) const {
  const std::size_t n = width;
  const std::size_t keys = times.size();
  const std::size_t stride = interpolation == Interpolation::cubic ? 3 * n : n;
  const std::size_t value_at = interpolation == Interpolation::cubic ? n : 0;  // a cubic key's value follows its in-tangent
  float fixed[4] = {0, 0, 0, 0};
  if (path == Path::weights) pose.weights.resize(n);
  float* out = path == Path::weights ? pose.weights.data() : fixed;
  auto key = [&](std::size_t k, std::size_t part) { return &values[k * stride + part]; };
  if (keys == 1 || t <= times.front()) {
    std::copy_n(key(0, value_at), n, out);
  } else if (t >= times.back()) {
    std::copy_n(key(keys - 1, value_at), n, out);
  } else {
    const std::size_t k = static_cast<std::size_t>(std::upper_bound(times.begin(), times.end(), t) - times.begin()) - 1;
    const float t0 = times[k], t1 = times[k + 1], td = t1 - t0, u = (t - t0) / td;
    switch (interpolation) {
      case Interpolation::step: std::copy_n(key(k, 0), n, out); break;
      case Interpolation::linear:
        if (path == Path::rotation) {
          const Quat q = slerp({key(k, 0)[0], key(k, 0)[1], key(k, 0)[2], key(k, 0)[3]},
                               {key(k + 1, 0)[0], key(k + 1, 0)[1], key(k + 1, 0)[2], key(k + 1, 0)[3]}, u);
          std::copy(q.begin(), q.end(), out);
        } else {
          for (std::size_t c = 0; c < n; ++c) out[c] = key(k, 0)[c] * (1 - u) + key(k + 1, 0)[c] * u;
        }
        break;
      case Interpolation::cubic: {
        // Hermite between key k's value and out-tangent and key k+1's in-tangent and value.
        const float u2 = u * u, u3 = u2 * u;
        const float h00 = 2 * u3 - 3 * u2 + 1, h10 = u3 - 2 * u2 + u, h01 = -2 * u3 + 3 * u2, h11 = u3 - u2;
        const float* p0 = key(k, n);
        const float* m0 = key(k, 2 * n);
        const float* m1 = key(k + 1, 0);
        const float* p1 = key(k + 1, n);
        for (std::size_t c = 0; c < n; ++c) out[c] = h00 * p0[c] + h10 * td * m0[c] + h01 * p1[c] + h11 * td * m1[c];
        break;
      }
    }
  }
  switch (path) {
    case Path::translation: std::copy_n(out, 3, pose.t.begin()); break;
    case Path::scale: std::copy_n(out, 3, pose.s.begin()); break;
    case Path::rotation: pose.r = normalized({out[0], out[1], out[2], out[3]}); break;
    case Path::weights: break;  // written in place
  }
}

/// The morph targets of a node's mesh (0: none, or no mesh).
std::size_t targets_of(const tinygltf::Model& model, const tinygltf::Node& n) {
  if (n.mesh < 0 || static_cast<std::size_t>(n.mesh) >= model.meshes.size()) return 0;
  const tinygltf::Mesh& m = model.meshes[static_cast<std::size_t>(n.mesh)];
  return m.primitives.empty() ? 0 : m.primitives.front().targets.size();
}

NodeAnimation::NodeAnimation(const tinygltf::Model& model, const Accessors& acc, const std::vector<std::size_t>& animations, std::vector<int> parent,
                             std::size_t& skipped_weights)
    : parent_(std::move(parent)) {
  skipped_weights = 0;
  rest_.resize(model.nodes.size());
  moves_.assign(model.nodes.size(), false);
  weights_move_.assign(model.nodes.size(), false);
  std::uint64_t weights_total = 0;
  for (std::size_t i = 0; i < model.nodes.size(); ++i) {
    const tinygltf::Node& n = model.nodes[i];
    const std::string at = "nodes[" + std::to_string(i) + "]";
    NodePose& p = rest_[i];
    auto finite = [&](const std::vector<double>& v, const char* key) {
      for (double d : v)
        if (!std::isfinite(d) || std::fabs(d) > 3e38) acc.fail(at + "." + key, "is not a finite number");
    };
    finite(n.matrix, "matrix");
    finite(n.translation, "translation");
    finite(n.rotation, "rotation");
    finite(n.scale, "scale");
    if (n.matrix.size() == 16) {
      p.has_matrix = true;
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 4; ++c) p.matrix.m[r][c] = static_cast<float>(n.matrix[static_cast<std::size_t>(c) * 4 + static_cast<std::size_t>(r)]);  // column-major
      Affine inverse;
      if (!p.matrix.inverse(inverse)) acc.fail(at + ".matrix", "cannot be inverted (or is not finite in single precision)");
    } else if (!n.matrix.empty()) {
      acc.fail(at + ".matrix", "expected 16 numbers");
    }
    if (n.translation.size() == 3) for (int c = 0; c < 3; ++c) p.t[static_cast<std::size_t>(c)] = static_cast<float>(n.translation[static_cast<std::size_t>(c)]);
    if (n.scale.size() == 3) for (int c = 0; c < 3; ++c) p.s[static_cast<std::size_t>(c)] = static_cast<float>(n.scale[static_cast<std::size_t>(c)]);
    if (n.rotation.size() == 4)
      p.r = normalized({static_cast<float>(n.rotation[0]), static_cast<float>(n.rotation[1]), static_cast<float>(n.rotation[2]), static_cast<float>(n.rotation[3])});
    // Morph weights: the node's, else its mesh's, else 0 each.
    if (const std::size_t targets = targets_of(model, n)) {
      weights_total += targets;  // every node's weights, and a copy of them in each evaluation's poses
      require_memory(8 * weights_total, "the nodes' morph weights", acc.file() + ": " + at + ".weights");
      const tinygltf::Mesh& m = model.meshes[static_cast<std::size_t>(n.mesh)];
      const bool own = !n.weights.empty();
      const std::vector<double>& w = own ? n.weights : m.weights;
      const std::string wat = own ? at + ".weights" : "meshes[" + std::to_string(n.mesh) + "].weights";
      if (!w.empty() && w.size() != targets)
        acc.fail(wat, std::to_string(w.size()) + " weights for a mesh of " + std::to_string(targets) + " morph targets");
      for (double d : w)
        if (!std::isfinite(d) || std::fabs(d) > 3e38) acc.fail(wat, "is not a finite number");
      p.weights.assign(targets, 0.0f);
      for (std::size_t k = 0; k < w.size(); ++k) p.weights[k] = static_cast<float>(w[k]);
    }
  }
  for (std::size_t a : animations) {
    const tinygltf::Animation& anim = model.animations.at(a);
    for (std::size_t c = 0; c < anim.channels.size(); ++c) {
      const tinygltf::AnimationChannel& ch = anim.channels[c];
      const std::string at = "animations[" + std::to_string(a) + "].channels[" + std::to_string(c) + "]";
      Channel out;
      if (ch.target_path == "translation") out.path = Channel::Path::translation;
      else if (ch.target_path == "rotation") out.path = Channel::Path::rotation, out.width = 4;
      else if (ch.target_path == "scale") out.path = Channel::Path::scale;
      else if (ch.target_path == "weights") out.path = Channel::Path::weights;
      else acc.fail(at + ".target.path", "unknown path '" + ch.target_path.substr(0, 40) + "'");
      if (ch.target_node < 0 || static_cast<std::size_t>(ch.target_node) >= model.nodes.size())
        acc.fail(at + ".target.node", "node " + std::to_string(ch.target_node) + " does not exist");
      out.node = static_cast<std::size_t>(ch.target_node);
      if (out.path == Channel::Path::weights) {
        out.width = rest_[out.node].weights.size();
        if (out.width == 0) {  // a node without morph targets: nothing to weigh
          ++skipped_weights;
          continue;
        }
      }
      if (ch.sampler < 0 || static_cast<std::size_t>(ch.sampler) >= anim.samplers.size())
        acc.fail(at + ".sampler", "sampler " + std::to_string(ch.sampler) + " does not exist");
      const tinygltf::AnimationSampler& s = anim.samplers[static_cast<std::size_t>(ch.sampler)];
      const std::string sat = "animations[" + std::to_string(a) + "].samplers[" + std::to_string(ch.sampler) + "]";
      if (s.interpolation == "LINEAR") out.interpolation = Channel::Interpolation::linear;
      else if (s.interpolation == "STEP") out.interpolation = Channel::Interpolation::step;
      else if (s.interpolation == "CUBICSPLINE") out.interpolation = Channel::Interpolation::cubic;
      else acc.fail(sat + ".interpolation", "unknown interpolation '" + s.interpolation.substr(0, 40) + "'");
      out.times = acc.floats(s.input, 1, sat + ".input");
      for (std::size_t k = 1; k < out.times.size(); ++k)
        if (!(out.times[k] > out.times[k - 1]))
          acc.fail(sat + ".input", "key times must increase: key " + std::to_string(k) + " at " + seconds(out.times[k]) + " after " +
                                       seconds(out.times[k - 1]));
      // Weights are SCALARs, one per target a key; the others one VEC3 or VEC4 a key.
      const std::size_t n = out.width, per = out.path == Channel::Path::weights ? 1 : n;
      out.values = acc.floats(s.output, static_cast<int>(per), sat + ".output");
      const std::size_t per_key = (out.interpolation == Channel::Interpolation::cubic ? 3u : 1u) * n;
      if (out.values.size() != out.times.size() * per_key)
        acc.fail(sat + ".output", std::to_string(out.values.size() / n) + " values for " + std::to_string(out.times.size()) + " keys (" +
                                      s.interpolation + " needs " + std::to_string(per_key / n) + " a key" +
                                      (out.path == Channel::Path::weights ? ", of " + std::to_string(n) + " weights" : "") + ")");
      duration_ = std::max(duration_, out.times.back());
      if (out.path == Channel::Path::weights) {
        weights_move_[out.node] = true;
      } else {
        if (rest_[out.node].has_matrix) acc.fail(at + ".target.node", "an animated node must not have a matrix");
        moves_[out.node] = true;
      }
      channels_.push_back(std::move(out));
    }
  }
  channels_of_.resize(rest_.size());
  for (std::size_t c = 0; c < channels_.size(); ++c) channels_of_[channels_[c].node].push_back(c);
  // Whether each node's world moves: it or an ancestor does (memoised down from the roots).
  std::vector<signed char> known(rest_.size(), -1);
  std::vector<std::size_t> chain;
  for (std::size_t n = 0; n < rest_.size(); ++n) {
    chain.clear();
    std::size_t k = n;
    while (known[k] < 0) {
      chain.push_back(k);
      if (parent_[k] < 0) break;
      k = static_cast<std::size_t>(parent_[k]);
    }
    bool moving = known[k] > 0;
    for (auto it = chain.rbegin(); it != chain.rend(); ++it) {
      moving = moving || moves_[*it];
      known[*it] = moving ? 1 : 0;
    }
  }
  world_moves_.assign(rest_.size(), false);
  for (std::size_t n = 0; n < rest_.size(); ++n) world_moves_[n] = known[n] > 0;
}

void NodeAnimation::poses(float t, std::vector<NodePose>& out) const {
  out = rest_;
  for (const Channel& c : channels_) c.apply(t, out[c.node]);
}

Affine NodeAnimation::world_at(std::size_t node, float t) const {
  Affine world;
  for (int k = static_cast<int>(node); k >= 0; k = parent_[static_cast<std::size_t>(k)]) {  // the graph is checked acyclic
    NodePose pose = rest_[static_cast<std::size_t>(k)];
    for (std::size_t c : channels_of_[static_cast<std::size_t>(k)]) channels_[c].apply(t, pose);
    world = pose.local() * world;
  }
  return world;
}

void NodeAnimation::worlds(const std::vector<NodePose>& poses, std::vector<Affine>& out) const {
  // Each node's world transform, its ancestors' first (memoised up the parent chain).
  out.assign(poses.size(), Affine{});
  std::vector<char> done(poses.size(), 0);
  std::vector<std::size_t> chain;
  for (std::size_t n = 0; n < poses.size(); ++n) {
    chain.clear();
    for (std::size_t k = n; !done[k];) {
      chain.push_back(k);
      if (parent_[k] < 0) break;
      k = static_cast<std::size_t>(parent_[k]);
    }
    for (auto it = chain.rbegin(); it != chain.rend(); ++it) {
      const int p = parent_[*it];
      out[*it] = p < 0 ? poses[*it].local() : out[static_cast<std::size_t>(p)] * poses[*it].local();
      done[*it] = 1;
    }
  }
}

}  // namespace atracer::gltf

namespace atracer::gltf {

std::vector<std::size_t> select_animations(const tinygltf::Model& model, const Accessors& acc, const std::string& which) {
  std::vector<std::size_t> out;
  if (which.empty() || which == "all") {
    for (std::size_t a = 0; a < model.animations.size(); ++a) out.push_back(a);
    return out;
  }
  for (std::size_t a = 0; a < model.animations.size(); ++a)
    if (model.animations[a].name == which || std::to_string(a) == which) return {a};
  std::string names;
  for (std::size_t a = 0; a < model.animations.size() && a < 8; ++a)
    names += (a ? ", " : "") + std::to_string(a) + (model.animations[a].name.empty() ? "" : " (" + model.animations[a].name.substr(0, 40) + ")");
  acc.fail("animations", "no animation " + quote_token(which) + " (it has " + std::to_string(model.animations.size()) + (names.empty() ? "" : ": " + names) +
                             (model.animations.size() > 8 ? ", ..." : "") + "; --animation takes an index, a name or all)");
}

}  // namespace atracer::gltf
