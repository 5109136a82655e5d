#pragma once
/// \file glTF 2.0 node animation (issue 45): each node's translation,
/// rotation and scale (or fixed matrix), animation channels sampled LINEAR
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
  bool has_matrix = false;
  Affine matrix;
  Affine local() const;
};

/// One animated property of one node.
struct Channel {
  enum class Path { translation, rotation, scale };
  enum class Interpolation { linear, step, cubic };
  std::size_t node = 0;
  Path path = Path::translation;
  Interpolation interpolation = Interpolation::linear;
  std::vector<float> times;   ///< Strictly increasing.
  std::vector<float> values;  ///< Per key 3 or 4 floats (cubic: in-tangent, value, out-tangent).
  /// Sets the property of `pose` at time t (seconds).
  void apply(float t, NodePose& pose) const;
};

/// The scene's nodes and the channels of the animations that play.
class NodeAnimation {
 public:
  /// Reads every node's pose and the channels of `animations` (indices
  /// into the file's; "weights" channels are skipped, with `weight_channels`
  /// counting them). Throws Error naming the JSON path.
  NodeAnimation(const tinygltf::Model& model, const Accessors& acc, const std::vector<std::size_t>& animations, std::size_t& weight_channels);
  /// The last key time of any channel (0: nothing moves).
  float duration() const { return duration_; }
  bool node_moves(std::size_t node) const { return moves_.at(node); }
  /// Every node's local transform at time t.
  void poses(float t, std::vector<NodePose>& out) const;

 private:
  std::vector<NodePose> rest_;
  std::vector<Channel> channels_;
  std::vector<bool> moves_;
  float duration_ = 0;
};

}  // namespace atracer::gltf
