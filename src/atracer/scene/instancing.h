#pragma once
/// \file A scene's objects (issue 44): the meshes its triangles come from and
/// the instances that place them, frame by frame. A Scene keeps its
/// triangles as one soup (which shading, the thesis's tables and --flatten
/// use) and, where the loader knows them, this description beside it
/// (Scene::instancing), which a two-level structure builds from: instance
/// i's triangles are the soup's soup_of(first_triangle[i] + k) for its mesh's
/// triangles k, its vertices the mesh's under the instance's transform of
/// that frame.
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "atracer/core/affine.h"
#include "atracer/scene/scene.h"

namespace atracer {

struct SceneInstance {
  std::uint32_t mesh = 0;
};

/// Where every instance's transform (object to world) of each frame comes
/// from: stored (StoredMotion) or evaluated on demand, as FrameSource's
/// positions, so that many instances over many frames need not sit in memory.
class InstanceMotion {
 public:
  virtual ~InstanceMotion() = default;
  virtual std::size_t frame_count() const = 0;
  /// Writes frame's transforms, one per instance, into out.
  virtual void transforms(std::size_t frame, std::vector<Affine>& out) const = 0;
};

/// Transforms held in memory: per instance one for every frame, or one per frame.
class StoredMotion final : public InstanceMotion {
 public:
  StoredMotion(std::size_t frames, std::vector<std::vector<Affine>> per_instance);
  std::size_t frame_count() const override { return frames_; }
  void transforms(std::size_t frame, std::vector<Affine>& out) const override;

 private:
  std::size_t frames_;
  std::vector<std::vector<Affine>> per_instance_;
};

/// Transforms evaluated by a function of the frame.
class FunctionMotion final : public InstanceMotion {
 public:
  using Fn = std::function<void(std::size_t frame, std::vector<Affine>& out)>;
  FunctionMotion(std::size_t frames, Fn fn) : frames_(frames), fn_(std::move(fn)) {}
  std::size_t frame_count() const override { return frames_; }
  void transforms(std::size_t frame, std::vector<Affine>& out) const override { fn_(frame, out); }

 private:
  std::size_t frames_;
  Fn fn_;
};

/// Frames [first, first + count) of another motion (--frames).
class SubrangeMotion final : public InstanceMotion {
 public:
  SubrangeMotion(std::shared_ptr<const InstanceMotion> base, std::size_t first, std::size_t count)
      : base_(std::move(base)), first_(first), count_(count) {}
  std::size_t frame_count() const override { return count_; }
  void transforms(std::size_t frame, std::vector<Affine>& out) const override { base_->transforms(first_ + frame, out); }

 private:
  std::shared_ptr<const InstanceMotion> base_;
  std::size_t first_, count_;
};

struct Instancing {
  /// Each mesh's triangles and positions: one frame (static), or as many as
  /// the scene (it deforms).
  std::vector<Scene> meshes;
  std::vector<SceneInstance> instances;
  std::shared_ptr<const InstanceMotion> motion;  ///< The instances' transforms, frame by frame.
  /// Per instance: its first triangle in the instances' order (instance i's
  /// k-th triangle is number first_triangle[i] + k there).
  std::vector<std::uint32_t> first_triangle;
  /// The soup's triangle of each in the instances' order (a permutation of
  /// the soup's), or empty where the orders are the same.
  std::vector<std::uint32_t> soup_triangle;
  /// True: the scene stores no soup (its indices are empty; the forest's
  /// billion triangles), and its triangles are the instances' alone, in the
  /// instances' order (soup_triangle empty): what a view's InstancedFrame
  /// shades from, and what flatten_instances() stores on --flatten. The
  /// meshes' material ids then index the scene's materials.
  bool soupless = false;
  /// The soup's number of triangle t of the instances' order.
  std::uint32_t soup_of(std::uint32_t t) const { return soup_triangle.empty() ? t : soup_triangle[t]; }

  /// Each soup triangle's instance (the instance whose mesh holds it).
  std::vector<std::uint32_t> owners() const;
  std::size_t instanced_triangles() const;  ///< The triangles of every instance (the soup's count).
  std::size_t unique_triangles() const;     ///< The triangles of every mesh once.
  bool mesh_deforms(std::size_t m) const { return meshes.at(m).frame_count() > 1; }
  /// Frame's transforms, one per instance; throws Error for a count that is not the instances'.
  void transforms(std::size_t frame, std::vector<Affine>& out) const;
  /// Fills first_triangle from the meshes, and checks the description
  /// against the soup it describes (`flat`: its triangle count and frames,
  /// which the motion has too; every mesh's frames 1 or the scene's;
  /// soup_triangle empty or a permutation; a soupless scene: no soup
  /// triangles, and fewer than 2^32 - 1 of the instances', which hits number
  /// in 32 bits).
  /// Throws Error naming the scene.
  void finish(const Scene& flat);
  /// The same over frames [first, first + count) (select_frames).
  std::shared_ptr<Instancing> subrange(std::size_t first, std::size_t count) const;
};

/// A soup triangle's instance, for hits' instance ids and shading: where
/// the soup keeps the instances' order, first_triangle searched from a
/// bucket of 2^shift triangles (about four buckets an instance: the
/// instance at each bucket's start, then a search among the few that start
/// inside it; a binary search of a forest's 10,000 instances was 5% of its
/// raycast frames), no table of every triangle (a forest's billion would
/// need 4 GB); else such a table of each soup triangle's owner.
class InstanceOwners {
 public:
  InstanceOwners() = default;
  explicit InstanceOwners(const Instancing& inst);
  /// Throws Error for a triangle out of range.
  std::uint32_t of(std::uint32_t triangle) const;
  /// Instance i's first triangle (the instances' order).
  std::uint32_t first(std::uint32_t i) const { return first_[i]; }
  /// The instances' triangles (Instancing::instanced_triangles).
  std::size_t triangle_count() const { return triangles_; }

 private:
  std::vector<std::uint32_t> first_, table_, bucket_;
  unsigned shift_ = 0;
  std::size_t triangles_ = 0;
};

}  // namespace atracer
