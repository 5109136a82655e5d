#include "atracer/scene/gltf_deform.h"

#include <algorithm>
#include <cmath>
#include <thread>

#include "atracer/util/error.h"
#include "atracer/util/parallel.h"

namespace atracer::gltf {

DeformFrames::DeformFrames(Deformation d, std::shared_ptr<const NodeAnimation> animation, double fps, std::size_t frames)
    : d_(std::move(d)), animation_(std::move(animation)), fps_(fps), frames_(frames) {
  // Every per-vertex array one entry a vertex (empty: none), every joint one of the skin's.
  if (!d_.base) throw Error("glTF deformation: no vertices");
  const DeformBase& b = *d_.base;
  const std::size_t n = b.positions.size();
  bool ok = b.normals.empty() || b.normals.size() == n;
  for (const MorphTarget& t : b.targets)
    ok = ok && (t.positions.empty() || t.positions.size() == n) && (t.normals.empty() || t.normals.size() == n);
  if (const SkinBinding* s = d_.skin.get()) {
    ok = ok && s->inverse_bind.size() == s->joints.size() && s->joint.size() == n * s->influences && s->weight.size() == n * s->influences;
    for (std::size_t i = 0; ok && i < s->joint.size(); ++i) ok = s->weight[i] == 0 || s->joint[i] < s->joints.size();
  }
  if (!ok) throw Error("glTF deformation: per-vertex arrays of other lengths than the mesh's " + std::to_string(n) + " vertices");
}

void DeformFrames::evaluate(float t, std::vector<Vec3>& positions, std::vector<Vec3>& normals, unsigned threads) const {
  std::vector<NodePose> poses;
  animation_->poses(t, poses);
  const std::vector<float>& weights = poses.at(d_.node).weights;
  // Each joint's skinning matrix: its world transform times its inverse bind matrix.
  std::vector<Affine> joint;
  if (d_.skin) {
    std::vector<Affine> world;
    animation_->worlds(poses, world);
    joint.resize(d_.skin->joints.size());
    for (std::size_t j = 0; j < joint.size(); ++j) joint[j] = world[d_.skin->joints[j]] * d_.skin->inverse_bind[j];
  }
  // The targets that weigh anything (a weight of 0, or a target of no deltas, adds nothing).
  const DeformBase& b = *d_.base;
  std::vector<std::size_t> active;
  for (std::size_t k = 0; d_.morph && k < b.targets.size() && k < weights.size(); ++k)
    if (weights[k] != 0 && (!b.targets[k].positions.empty() || !b.targets[k].normals.empty())) active.push_back(k);
  const std::size_t n = b.positions.size();
  const bool with_normals = !b.normals.empty();
  positions.resize(n);
  normals.resize(with_normals ? n : 0);
  if (threads == 0) threads = LoopThreads::current();
  if (threads == 0) threads = std::max(1u, std::thread::hardware_concurrency());
  parallel_chunks(n, threads, [&](std::size_t begin, std::size_t end) {
    for (std::size_t v = begin; v < end; ++v) {
      Vec3 p = b.positions[v], nm = with_normals ? b.normals[v] : Vec3{0, 0, 0};
      for (std::size_t k : active) {
        const MorphTarget& target = b.targets[k];
        if (!target.positions.empty()) p = p + target.positions[v] * weights[k];
        if (with_normals && !target.normals.empty()) nm = nm + target.normals[v] * weights[k];
      }
      if (d_.skin) {
        const SkinBinding& s = *d_.skin;
        const std::size_t at = v * s.influences;
        Affine m;
        float total = 0;
        for (int r = 0; r < 3; ++r)
          for (int c = 0; c < 4; ++c) m.m[r][c] = 0;
        for (unsigned i = 0; i < s.influences; ++i) {
          const float w = s.weight[at + i];
          if (w == 0) continue;
          total += w;
          const Affine& j = joint[s.joint[at + i]];
          for (int r = 0; r < 3; ++r)
            for (int c = 0; c < 4; ++c) m.m[r][c] += w * j.m[r][c];
        }
        if (total > 0) {
          p = m.point(p);
          // The normal under the inverse transpose (the cofactors), turned back where the blend mirrors.
          if (with_normals) nm = m.determinant() < 0 ? m.normal(nm) * -1.0f : m.normal(nm);
        }
      }
      positions[v] = p;
      if (with_normals) {
        const float l = length(nm);
        normals[v] = l > 0 && std::isfinite(l) ? nm / l : nm;
      }
    }
  });
}

void DeformFrames::cache(std::size_t frame) const {
  if (cached_ == frame) return;
  evaluate(static_cast<float>(static_cast<double>(frame) / fps_), positions_, normals_);
  cached_ = frame;
}

void DeformFrames::positions(std::size_t frame, std::vector<Vec3>& out) const {
  const std::lock_guard<std::mutex> lock(mutex_);
  cache(frame);
  out = positions_;
}

void DeformFrames::normals(std::size_t frame, std::vector<Vec3>& out) const {
  const std::lock_guard<std::mutex> lock(mutex_);
  cache(frame);
  out = normals_;
}

}  // namespace atracer::gltf
