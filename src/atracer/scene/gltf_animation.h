#pragma once
/// \file glTF 2.0 node animation (issue 45): each node's translation,
/// rotation and scale (or fixed matrix) and morph weights, animation
/// channels sampled LINEAR
/// (rotations by normalised slerp), STEP or CUBICSPLINE (Hermite, with the
/// in and out tangents), times outside a channel's keys clamped to its
/// first or last key, and the nodes' world transforms through the node
/// tree. Checked as the file is read (gltf::Accessors): key times finite
/// and strictly increasing, values finite, and a channel's counts its
/// sampler's.
#include <array>
#include <cstddef>
#include <string>
#include <vector>

#include "atracer/core/affine.h"
#include "atracer/scene/gltf_accessors.h"

namespace tinygltf {
class Model;
}

namespace atracer::gltf {

/// A node's local transform: TRS (rotation a unit quaternion x, y, z, w), or a matrix.
struct NodePose {
  std::array<float, 3> t{0, 0, 0}, s{1, 1, 1};
  std::array<float, 4> r{0, 0, 0, 1};
  std::vector<float> weights;  ///< Its mesh's morph-target weights (node's, else mesh's, else 0).
  bool has_matrix = false;
  Affine matrix;
  Affine local() const;
};

/// One animated property of one node.
struct Channel {
  enum class Path { translation, rotation, scale, weights };
  enum class Interpolation { linear, step, cubic };
  std::size_t node = 0;
  Path path = Path::translation;
  Interpolation interpolation = Interpolation::linear;
  std::vector<float> times;   ///< Strictly increasing.
  std::size_t width = 3;      ///< Floats a value: 3, 4 (rotation) or the node's morph targets (weights).
  std::vector<float> values;  ///< Per key `width` floats (cubic: in-tangent, value, out-tangent).
  /// Sets the property of `pose` at time t (seconds).
  void apply(float t, NodePose& pose) const;
};

/// The scene's nodes and the channels of the animations that play.
class NodeAnimation {
 public:
  /// Reads every node's pose and the channels of `animations` (indices
  /// into the file's), with `parent` each node's parent (-1: a root).
  /// "weights" channels of nodes without morph targets are skipped, with
  /// `skipped_weights` counting them. Throws Error naming the JSON path.
  NodeAnimation(const tinygltf::Model& model, const Accessors& acc, const std::vector<std::size_t>& animations, std::vector<int> parent,
                std::size_t& skipped_weights);
  /// The last key time of any channel (0: nothing moves).
  float duration() const { return duration_; }
  /// Whether the node's transform is animated.
  bool node_moves(std::size_t node) const { return moves_.at(node); }
  /// Whether the node's world transform changes: it or an ancestor moves.
  bool world_moves(std::size_t node) const { return world_moves_.at(node); }
  /// Whether the node's morph weights are animated.
  bool weights_move(std::size_t node) const { return weights_move_.at(node); }
  /// A node's pose before any animation.
  const NodePose& rest(std::size_t node) const { return rest_.at(node); }
  /// Every node's local transform and weights at time t.
  void poses(float t, std::vector<NodePose>& out) const;
  /// Every node's world transform from its poses (through the node tree).
  void worlds(const std::vector<NodePose>& poses, std::vector<Affine>& out) const;
  /// One node's world transform at time t, from its own chain of ancestors alone.
  Affine world_at(std::size_t node, float t) const;
  const std::vector<int>& parents() const { return parent_; }

 private:
  std::vector<NodePose> rest_;
  std::vector<Channel> channels_;
  std::vector<std::vector<std::size_t>> channels_of_;  ///< Each node's channels.
  std::vector<int> parent_;
  std::vector<bool> moves_, weights_move_, world_moves_;
  float duration_ = 0;
};

}  // namespace atracer::gltf

namespace atracer::gltf {

/// The animations that play: "all" (or empty) every one, else one named by
/// its index or its name. Throws Error naming the file where none matches.
std::vector<std::size_t> select_animations(const tinygltf::Model& model, const Accessors& acc, const std::string& which);

}  // namespace atracer::gltf
