#include "atracer/scene/instancing.h"

#include <algorithm>
#include <cstdint>

#include "atracer/util/error.h"

namespace atracer {

std::size_t Instancing::instanced_triangles() const {
  std::size_t n = 0;
  for (const SceneInstance& i : instances) n += meshes.at(i.mesh).triangle_count();
  return n;
}

std::vector<std::uint32_t> Instancing::owners() const {
  std::vector<std::uint32_t> owner(instanced_triangles(), kInvalidId);
  for (std::size_t i = 0; i < instances.size(); ++i)
    for (std::size_t k = 0; k < meshes.at(instances[i].mesh).triangle_count(); ++k)
      owner.at(soup_of(static_cast<std::uint32_t>(first_triangle.at(i) + k))) = static_cast<std::uint32_t>(i);
  return owner;
}

InstanceOwners::InstanceOwners(const Instancing& inst) : first_(inst.first_triangle), triangles_(inst.instanced_triangles()) {
  if (!inst.soup_triangle.empty()) {
    table_ = inst.owners();
    return;
  }
  if (triangles_ == 0 || first_.empty()) return;
  while (shift_ < 31 && (triangles_ >> (shift_ + 1)) >= 4 * first_.size()) ++shift_;
  bucket_.resize(((triangles_ - 1) >> shift_) + 1);
  std::uint32_t i = 0;
  for (std::size_t b = 0; b < bucket_.size(); ++b) {
    const auto start = static_cast<std::uint32_t>(b << shift_);
    while (i + 1 < first_.size() && first_[i + 1] <= start) ++i;
    bucket_[b] = i;
  }
}

std::uint32_t InstanceOwners::of(std::uint32_t triangle) const {
  ATRACER_CHECK(triangle < triangles_, "triangle out of range");
  if (!table_.empty()) return table_[triangle];
  const std::size_t b = triangle >> shift_;
  // The owner is the bucket's first instance or one that starts inside the bucket.
  const auto lo = first_.begin() + bucket_[b];
  const auto hi = b + 1 < bucket_.size() ? first_.begin() + bucket_[b + 1] + 1 : first_.end();
  return static_cast<std::uint32_t>(std::upper_bound(lo, hi, triangle) - first_.begin() - 1);
}

std::size_t Instancing::unique_triangles() const {
  std::size_t n = 0;
  for (const Scene& m : meshes) n += m.triangle_count();
  return n;
}

StoredMotion::StoredMotion(std::size_t frames, std::vector<std::vector<Affine>> per_instance)
    : frames_(frames), per_instance_(std::move(per_instance)) {
  for (std::size_t i = 0; i < per_instance_.size(); ++i)
    if (per_instance_[i].size() != 1 && per_instance_[i].size() != frames_)
      throw Error("instance " + std::to_string(i) + " has " + std::to_string(per_instance_[i].size()) + " transforms for " +
                  std::to_string(frames_) + " frames");
}

void StoredMotion::transforms(std::size_t frame, std::vector<Affine>& out) const {
  out.resize(per_instance_.size());
  for (std::size_t i = 0; i < out.size(); ++i) out[i] = per_instance_[i].size() == 1 ? per_instance_[i][0] : per_instance_[i].at(frame);
}

void Instancing::transforms(std::size_t frame, std::vector<Affine>& out) const {
  motion->transforms(frame, out);
  if (out.size() != instances.size())
    throw Error("frame " + std::to_string(frame) + " has " + std::to_string(out.size()) + " instance transforms for " +
                std::to_string(instances.size()) + " instances");
}

void Instancing::finish(const Scene& flat) {
  const std::size_t frames = flat.frame_count();
  if (!motion || motion->frame_count() != frames)
    throw Error(flat.name, 0, "its instances' motion has " + std::to_string(motion ? motion->frame_count() : 0) + " frames, the scene " +
                                  std::to_string(frames));
  for (std::size_t m = 0; m < meshes.size(); ++m) {
    const std::size_t f = meshes[m].frame_count();
    if (f != 1 && f != frames)
      throw Error(flat.name, 0, "mesh " + std::to_string(m) + " has " + std::to_string(f) + " frames, the scene " + std::to_string(frames));
  }
  first_triangle.clear();
  std::size_t at = 0;
  for (std::size_t i = 0; i < instances.size(); ++i) {
    const SceneInstance& inst = instances[i];
    if (inst.mesh >= meshes.size())
      throw Error(flat.name, 0, "instance " + std::to_string(i) + " names mesh " + std::to_string(inst.mesh) + " of " + std::to_string(meshes.size()));
    first_triangle.push_back(static_cast<std::uint32_t>(std::min<std::size_t>(at, 0xFFFFFFFFu)));
    at += meshes[inst.mesh].triangle_count();
  }
  if (at > 0xFFFFFFFEu)
    throw Error(flat.name, 0, "its instances have " + std::to_string(at) +
                                  " triangles; a hit numbers its triangle in 32 bits, so at most 4294967294");
  if (soupless) {
    if (flat.triangle_count() != 0 || !soup_triangle.empty())
      throw Error(flat.name, 0, "a scene of instances alone stores no triangles of its own");
    return;
  }
  if (at != flat.triangle_count())
    throw Error(flat.name, 0, "its instances have " + std::to_string(at) + " triangles, the scene " + std::to_string(flat.triangle_count()));
  if (!soup_triangle.empty()) {
    std::vector<std::uint8_t> seen(at, 0);
    bool ok = soup_triangle.size() == at;
    for (std::size_t k = 0; ok && k < soup_triangle.size(); ++k) {
      ok = soup_triangle[k] < at && !seen[soup_triangle[k]];
      if (ok) seen[soup_triangle[k]] = 1;
    }
    if (!ok) throw Error(flat.name, 0, "its instances' triangles are not a permutation of the scene's");
  }
}

std::shared_ptr<Instancing> Instancing::subrange(std::size_t first, std::size_t count) const {
  auto out = std::make_shared<Instancing>(*this);
  out->motion = std::make_shared<SubrangeMotion>(motion, first, count);
  for (Scene& m : out->meshes)
    if (m.frame_count() > 1) m.frames = std::make_shared<SubrangeFrames>(m.frames, first, count);
  return out;
}

}  // namespace atracer
