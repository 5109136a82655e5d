#pragma once
/// \file glTF 2.0 meshes that deform (issue 45): morph targets (POSITION
/// and NORMAL deltas weighted by the node's animated weights), then linear
/// blend skinning (each vertex under the weighted sum of its joints' world
/// transforms times their inverse bind matrices), evaluated frame by frame
/// as a FrameSource on all cores. A skinned mesh's vertices come out in
/// world space (its node's own transform is ignored, as the spec says); a
/// morphed mesh's in its node's space.
#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <mutex>
#include <vector>

#include "atracer/core/affine.h"
#include "atracer/scene/gltf_animation.h"
#include "atracer/scene/scene.h"

namespace atracer::gltf {

/// One morph target's deltas, one per vertex (normals: empty where it has none).
struct MorphTarget {
  std::vector<Vec3> positions, normals;
};

/// A skin bound to a mesh's vertices.
struct SkinBinding {
  std::vector<std::size_t> joints;  ///< The node of each joint.
  std::vector<Affine> inverse_bind;  ///< One per joint (identity where the file gives none).
  unsigned influences = 4;           ///< Joints a vertex: 4 (JOINTS_0) or 8 (with JOINTS_1).
  std::vector<std::uint32_t> joint;  ///< influences per vertex: indices into joints.
  std::vector<float> weight;         ///< influences per vertex, summing to 1 (all 0: the vertex stays in its bind pose).
};

/// A mesh's vertices and morph targets, shared by every node that deforms it.
struct DeformBase {
  std::vector<Vec3> positions, normals;  ///< The mesh's vertices (normals empty: none).
  std::vector<MorphTarget> targets;
};

/// What one node's deforming mesh is made of.
struct Deformation {
  std::shared_ptr<const DeformBase> base;
  bool morph = false;                       ///< Whether the targets apply (with the node's weights).
  std::shared_ptr<const SkinBinding> skin;  ///< Null: no skin.
  std::size_t node = 0;                     ///< The node whose weights apply.
};

/// The deformed vertices of frame k (time k / fps). A frame's positions and
/// normals are evaluated together and kept for the next call of either.
class DeformFrames final : public FrameSource {
 public:
  DeformFrames(Deformation d, std::shared_ptr<const NodeAnimation> animation, double fps, std::size_t frames);
  std::size_t frame_count() const override { return frames_; }
  void positions(std::size_t frame, std::vector<Vec3>& out) const override;
  std::size_t normal_count() const override { return d_.base->normals.size(); }
  void normals(std::size_t frame, std::vector<Vec3>& out) const override;
  /// The deformed positions and normals at time t (seconds), without the
  /// cache, on `threads` threads (0: LoopThreads' count for this thread,
  /// else every core; the result is the same for any).
  void evaluate(float t, std::vector<Vec3>& positions, std::vector<Vec3>& normals, unsigned threads = 0) const;

 private:
  void cache(std::size_t frame) const;
  Deformation d_;
  std::shared_ptr<const NodeAnimation> animation_;
  double fps_;
  std::size_t frames_;
  mutable std::mutex mutex_;
  mutable std::size_t cached_ = std::numeric_limits<std::size_t>::max();
  mutable std::vector<Vec3> positions_, normals_;
};

}  // namespace atracer::gltf
