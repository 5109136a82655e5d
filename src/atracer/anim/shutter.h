#pragma once
/// \file The shutter of a motion-blurred frame (--shutter, --shutter-offset)
/// and the geometry at its open and close. Frame f's shutter opens at scene
/// time f + offset and closes at f + offset + length (in frames; clamped to
/// the animation, so the last frame does not move); a ray's time u in [0, 1)
/// is the scene time f + offset + length u. Geometry at a scene time between
/// two frames is lerp_point of their positions (normals likewise); across
/// the shutter it moves on the straight line from its open to its close
/// (exact where the shutter lies within one frame interval, as with the
/// default offset 0; a chord of the two segments where it spans a frame).
#include <cstddef>
#include <memory>
#include <vector>

#include "atracer/scene/scene.h"

namespace atracer {

struct Shutter {
  float length = 0;  ///< --shutter: the fraction of a frame interval it is open (0: off, at most 1).
  float offset = 0;  ///< --shutter-offset: where it opens, in frames from the frame's own time, in [-1, 1].
  bool on() const { return length > 0; }
  /// Throws Error (naming the flags) for a length outside [0, 1] or an offset outside [-1, 1].
  void validate() const;
};

/// A camera between two: eye, look-at and up by lerp_point, the field of view linearly.
Camera lerp_camera(const Camera& open, const Camera& close, float time);

/// The positions (and normals) of a scene at one fractional scene time.
class TimedFrame {
 public:
  /// Loads scene time `tau` (clamped to [0, frames - 1]): frame floor(tau)
  /// lerped towards the next by the fraction. Where the two frames' triangles
  /// differ (Scene::topologies) it is the frame `keep` instead (the frame
  /// whose shutter this is: motion across a change of topology is not blurred).
  /// Returns false where it fell back to `keep`. `kept`: frame `keep`
  /// already loaded by the caller (it must outlive this frame's views), read
  /// instead of loading that frame again; null: every frame its own.
  bool load(const Scene& scene, double tau, std::size_t keep, const FrameData* kept = nullptr);
  /// The positions (frame floor(tau), fraction the rest where lerped).
  SceneView view() const;
  const Camera& camera() const { return camera_; }

 private:
  std::unique_ptr<FrameData> a_, b_;  ///< Frames it loaded itself.
  const FrameData* a_at_ = nullptr;    ///< The frame floor(tau): a_, or the caller's.
  std::vector<Vec3> positions_, normals_;
  bool lerped_ = false;
  float fraction_ = 0;
  Camera camera_;
};

/// The shutter's two ends for a frame: what a motion-blur structure builds
/// from. Where either end would cross a change of topology, both are the
/// frame itself (it does not move).
class ShutterFrames {
 public:
  explicit ShutterFrames(Shutter s) : shutter_(s) {}
  /// `kept`: frame `frame` as the caller has it loaded (TimedFrame::load), or null.
  void load(const Scene& scene, std::size_t frame, const FrameData* kept = nullptr);
  SceneView open() const { return open_.view(); }
  SceneView close() const { return close_.view(); }
  const Camera& open_camera() const { return open_.camera(); }
  const Camera& close_camera() const { return close_.camera(); }
  const Shutter& shutter() const { return shutter_; }

 private:
  Shutter shutter_;
  TimedFrame open_, close_;
};

}  // namespace atracer
