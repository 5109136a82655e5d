#include "atracer/anim/shutter.h"

#include <algorithm>
#include <cmath>

#include "atracer/core/motion.h"
#include "atracer/util/error.h"

namespace atracer {

void Shutter::validate() const {
  if (!(length >= 0 && length <= 1)) throw Error("--shutter must be in [0, 1] (the fraction of a frame interval), got " + std::to_string(length));
  if (!(offset >= -1 && offset <= 1)) throw Error("--shutter-offset must be in [-1, 1] (frames), got " + std::to_string(offset));
}

Camera lerp_camera(const Camera& open, const Camera& close, float time) {
  Camera c;
  c.eye = lerp_point(open.eye, close.eye, time);
  c.look_at = lerp_point(open.look_at, close.look_at, time);
  c.up = lerp_point(open.up, close.up, time);
  c.fov_y = open.fov_y + (close.fov_y - open.fov_y) * time;
  return c;
}

bool TimedFrame::load(const Scene& scene, double tau, std::size_t keep, const FrameData* kept) {
  const std::size_t frames = scene.frame_count();
  tau = std::clamp(tau, 0.0, static_cast<double>(frames - 1));
  auto f0 = static_cast<std::size_t>(std::floor(tau));
  const auto fraction = static_cast<float>(tau - static_cast<double>(f0));
  std::size_t f1 = std::min(f0 + 1, frames - 1);
  const bool same = scene.topology_at(f0) == scene.topology_at(keep) && scene.topology_at(f1) == scene.topology_at(keep);
  if (!same) f0 = f1 = keep;
  lerped_ = fraction > 0 && f1 != f0;
  fraction_ = fraction;
  // Frame f, the caller's `kept` where it has it loaded, else its own copy.
  auto frame = [&](std::size_t f, std::unique_ptr<FrameData>& own) -> const FrameData* {
    if (kept && f == keep && kept->frame() == keep) return kept;
    if (!own) own = std::make_unique<FrameData>(scene, f);
    else own->load(scene, f);
    return own.get();
  };
  a_at_ = frame(f0, a_);
  camera_ = scene.camera_at(f0);
  if (!lerped_) return same;
  const SceneView va = a_at_->view(), vb = frame(f1, b_)->view();
  positions_.resize(va.positions.size());
  for (std::size_t i = 0; i < positions_.size(); ++i) positions_[i] = lerp_point(va.positions[i], vb.positions[i], fraction);
  normals_.resize(va.normals.size());
  for (std::size_t i = 0; i < normals_.size(); ++i) normals_[i] = lerp_point(va.normals[i], vb.normals[i], fraction);
  camera_ = lerp_camera(camera_, scene.camera_at(f1), fraction);
  return same;
}

SceneView TimedFrame::view() const {
  SceneView v = a_at_->view();
  if (lerped_) {
    v.fraction = fraction_;
    v.positions = positions_;
    if (!v.normals.empty()) v.normals = normals_;
  }
  return v;
}

void ShutterFrames::load(const Scene& scene, std::size_t frame, const FrameData* kept) {
  const double open = static_cast<double>(frame) + static_cast<double>(shutter_.offset);
  const bool a = open_.load(scene, open, frame, kept);
  const bool b = close_.load(scene, open + static_cast<double>(shutter_.length), frame, kept);
  if (!a || !b) {  // a change of topology within the shutter: the frame does not move
    open_.load(scene, static_cast<double>(frame), frame, kept);
    close_.load(scene, static_cast<double>(frame), frame, kept);
  }
}

}  // namespace atracer
