#pragma once
/// \file The animation of an AFF scene (aff_loader.cpp): keyframed
/// transforms (`k NAME { transl | rot | scale }`, Kochanek-Bartels splines),
/// the transform hierarchy of `xs` and `x NAME` blocks, animated triangles
/// `tpa` (linear between keys), and AffFrames, which evaluates them all at a
/// frame's time. Internal to the AFF loader (aff_*.cpp).
#include <cstddef>
#include <cstdint>
#include <map>
#include <memory>
#include <numbers>
#include <string>
#include <utility>
#include <vector>

#include "atracer/core/affine.h"
#include "atracer/core/vec.h"
#include "atracer/scene/scene.h"
#include "atracer/scene/spline.h"

namespace atracer::aff {

class Lexer;

inline constexpr float kDegrees = std::numbers::pi_v<float> / 180.0f;

/// A keyframed transform: T(t) R(t) S(t), each track optional.
struct Animation {
  std::string where;  ///< "FILE:LINE" of the `k NAME {` block that began it, for messages.
  KbSpline<3> transl, scale;
  KbSpline<4> rot;  ///< Unit quaternions (w, x, y, z), sign-aligned key to key.
  Affine at(float t) const;
};

/// A transform of the hierarchy: the root (index 0), an `xs` or an `x NAME` block.
struct Node {
  int parent = -1;
  Affine local;                 ///< Static part (xs), identity for animated nodes.
  std::string animation;        ///< x NAME: keyframes NAME.
  const Animation* anim = nullptr;
  std::vector<std::pair<std::uint32_t, std::uint32_t>> ranges;  ///< Object-space vertex ranges [b, e).
  std::vector<std::pair<std::uint32_t, std::uint32_t>> normal_ranges;  ///< Object-space normal ranges [b, e).
};

/// A `tpa` triangle: per-key positions and normals of its three vertices.
struct AnimatedTriangle {
  int node = 0;                  ///< The transform it sits in.
  std::uint32_t vertex = 0;      ///< Its first vertex (3 in a row).
  std::uint32_t normal = 0;      ///< Its first normal (3 in a row).
  std::uint32_t triangle = 0;    ///< Its number among the scene's triangles.
  std::vector<float> times;      ///< Non-decreasing.
  std::vector<Vec3> pos, nrm;    ///< 3 per key.
  /// BART's viGetAnimatedTriangle: the first key before times[0], the last
  /// after the last, else linear between the keys with times[k] <= t < times[k+1].
  void at(float t, Vec3 p[3], Vec3 n[3]) const;
};

/// `k NAME { ... }` after the `k`: its transl, rot and scale tracks into
/// anims[NAME] (a track replaces an earlier one of the same kind); key times
/// that go backwards are a warning.
void read_keyframes(Lexer& lex, std::map<std::string, Animation>& anims, std::vector<std::string>& warnings);

/// `tpa N` + N x (time, 3 x (x y z nx ny nz)) after the `tpa`: a triangle in
/// transform `node` whose vertices and normals are keyed in time, linear
/// between keys (AnimatedTriangle::at); its `vertex` and `normal` are the caller's to set.
AnimatedTriangle read_animated_triangle(Lexer& lex, int node);

/// Points each `x NAME` node at anims[NAME]; a NAME without keyframes stays
/// the identity, with a warning naming `scene`.
void link_animations(std::vector<Node>& nodes, const std::map<std::string, Animation>& anims, const std::string& scene,
                     std::vector<std::string>& warnings);

/// Appends the camera of each of `frames` frames over [start, end] when
/// keyframes "camera" exist: `base` moved to eye = the translation, view =
/// the rotation of -z, up = the rotation of +y. A degenerate camera is an
/// Error naming the keyframe block's line and the frame.
void keyframed_cameras(const std::map<std::string, Animation>& anims, const Camera& base, float start, float end,
                       std::size_t frames, std::vector<Camera>& out);

/// Every frame of an AFF scene, evaluated on demand: each node's object-space
/// vertices and normals through its world transform at the frame's time, and
/// the animated triangles at that time.
class AffFrames final : public FrameSource {
 public:
  AffFrames(std::vector<Vec3> object, std::vector<Vec3> object_normals, std::vector<Node> nodes,
            std::vector<AnimatedTriangle> animated, std::shared_ptr<const std::map<std::string, Animation>> anims,
            float start, float end, std::size_t frames)
      : object_(std::move(object)), object_normals_(std::move(object_normals)), nodes_(std::move(nodes)),
        animated_(std::move(animated)), anims_(std::move(anims)), start_(start), end_(end), frames_(frames) {}
  std::size_t frame_count() const override { return frames_; }
  void positions(std::size_t frame, std::vector<Vec3>& out) const override;
  std::size_t normal_count() const override { return object_normals_.size(); }
  void normals(std::size_t frame, std::vector<Vec3>& out) const override;

  /// What aff_instances reads: the frame's time, each node's world
  /// transform at a time (parents before children), the object-space
  /// vertices, the nodes and the animated triangles.
  float time(std::size_t frame) const;
  std::vector<Affine> worlds(float t) const;
  const std::vector<Vec3>& object() const { return object_; }
  const std::vector<Node>& nodes() const { return nodes_; }
  const std::vector<AnimatedTriangle>& animated() const { return animated_; }

 private:

  std::vector<Vec3> object_, object_normals_;
  std::vector<Node> nodes_;
  std::vector<AnimatedTriangle> animated_;
  std::shared_ptr<const std::map<std::string, Animation>> anims_;  // nodes point into it
  float start_, end_;
  std::size_t frames_;
};

}  // namespace atracer::aff
