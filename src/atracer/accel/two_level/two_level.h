#pragma once
/// \file Two-level acceleration (issue 44): one bottom-level structure per
/// mesh, of any registered kind but Embree's, built or refitted on its own,
/// and a top level over the instances, rebuilt in O(n log n) of the
/// instances: the binned-SAH builder over the instances' world boxes
/// (PrimRefs, as every builder sees), collapsed to 8 wide (collapse_wide) and
/// stored in bvh8's 256-byte nodes, traversed with box_traversal.h's pieces:
/// SlabRay<8>, traverse_boxes, nearest_first or slot_order. A leaf slot
/// holds a few instances; each takes the ray into its object space (origin
/// and direction by the inverse transform, not normalised, so that t is the
/// world ray's parameter) and traces its mesh's structure. A hit carries the
/// instance and the mesh's triangle.
///
/// The rays' objects-space copies are rounded, so an object-space hit may lie
/// a little outside the instance's exact world box: the boxes are padded (see
/// world_box), and a two-level trace equals, hit for hit, the brute-force
/// loop over the instances that transforms the ray the same way (the test's
/// reference), and the flattened scene within the rounding of the
/// transforms.
///
/// Motion blur (issue 47): a mesh may be built for the shutter's two ends
/// (build_mesh_motion: make_motion_accel's structure, bvh8 or brute), and an
/// instance may move from its open transform to its close one
/// (build_top's `close`): a ray at time t enters the instance under
/// AffineMotion::at(t) (scale and translation lerped, rotation slerped,
/// about the centre of its mesh's box, mesh_pivot(m)) and
/// meets its mesh at t. The top level holds each moving instance's box over
/// the whole shutter (AffineMotion::sweep, padded as world_box pads), as
/// pbrt-v4's motion bounds do, so the top tree itself does not move.
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/accel/bvh/binned_sah.h"
#include "atracer/accel/bvh8/bvh8.h"
#include "atracer/accel/motion_accel.h"
#include "atracer/accel/common/wide_collapse.h"
#include "atracer/core/affine.h"
#include "atracer/core/affine_motion.h"
#include "atracer/core/bbox.h"
#include "atracer/core/triangle.h"

namespace atracer {

/// An instance in one frame: a mesh and the transform from its object space
/// to the world (any invertible affine map: rotation, non-uniform scale,
/// shear, mirroring).
struct InstanceView {
  std::uint32_t mesh = 0;
  Affine to_world;
};

/// A two-level scene's hit: the mesh's hit (t the world ray's parameter,
/// prim the mesh's triangle, u, v) and the instance.
struct InstanceHit {
  Hit hit;
  std::uint32_t instance = kInvalidId;
  bool valid() const { return hit.valid(); }
};

class TwoLevel {
 public:
  /// Instances per top-level leaf at most: one, so that a ray enters only
  /// the instances whose own box it meets (as Embree's instance leaves). Against 2,
  /// raycast at 256x256, 1 thread, 3 alternating rounds, render ms summed:
  /// robots (100 frames) 1216 -> 1188, 2,000 marbles (20) 568 -> 550, the
  /// kitchen 1041 -> 1040; the forest's 512x512 frame 101 -> 95 ms.
  static constexpr unsigned kMaxLeafInstances = 1;
  /// `bottom`: the meshes' structure (a make_accel name other than embree*,
  /// which has instancing of its own). Throws Error for any other name.
  explicit TwoLevel(std::string bottom);
  TwoLevel(const TwoLevel&) = delete;
  TwoLevel& operator=(const TwoLevel&) = delete;
  TwoLevel(TwoLevel&&) noexcept;
  TwoLevel& operator=(TwoLevel&&) noexcept;
  ~TwoLevel();

  const std::string& bottom_kind() const { return bottom_; }
  /// Makes room for `meshes` bottom levels (new ones unbuilt).
  void set_mesh_count(std::size_t meshes);
  std::size_t mesh_count() const { return meshes_.size(); }
  /// Builds mesh m's structure for `view` (which must stay valid while it
  /// traces where config asks for index leaves) and takes its object box.
  void build_mesh(std::size_t m, const SceneView& view, const BuildConfig& config);
  /// Refits mesh m's structure to `view` (the topology of its build).
  void refit_mesh(std::size_t m, const SceneView& view);
  /// Builds mesh m for triangles moving from `open` to `close` (the same
  /// triangles; both views stay valid while it traces): its structure
  /// becomes make_motion_accel(bottom) (Error for a bottom without motion
  /// blur), its object box the two ends' (linear motion stays within it).
  void build_mesh_motion(std::size_t m, const SceneView& open, const SceneView& close, const BuildConfig& config);
  /// Refits a mesh built by build_mesh_motion to new ends.
  void refit_mesh_motion(std::size_t m, const SceneView& open, const SceneView& close);
  /// Mesh m's structure (built or not: Error for a mesh index out of range).
  const Accel& mesh(std::size_t m) const;
  bool mesh_built(std::size_t m) const;
  /// Mesh m's object box as of its last build or refit (both ends' for one built for two).
  const BBox& mesh_box(std::size_t m) const { return meshes_.at(m).box; }
  /// What a moving instance of mesh m turns about: its box's centre (the origin for an empty mesh).
  Vec3 mesh_pivot(std::size_t m) const { return mesh_box(m).empty() ? Vec3{} : mesh_box(m).center(); }

  /// The top level over `instances` for this frame (every mesh they name
  /// built). Throws Error naming the instance for a mesh out of range or not
  /// built, or a transform that is not finite or not invertible. `config`:
  /// its threads and watertight (which the meshes were built with too).
  /// `close`: empty, or each instance at the shutter's close (the same
  /// meshes, in the same order; Error otherwise), `instances` then at its
  /// open: an instance whose two transforms differ moves between them.
  void build_top(std::span<const InstanceView> instances, const BuildConfig& config, std::span<const InstanceView> close = {});
  /// Whether an instance moves or a mesh was built for two ends (the last build_top's).
  bool moves() const;
  std::size_t instance_count() const { return instances_.size() + direct_.size(); }
  /// Instances whose transform is exactly the identity (a scene's still
  /// part) stay out of the top level: their meshes are traced with the
  /// world rays themselves, first, so that the rest start with their hits
  /// (the kitchen's room, the robots' city).
  std::size_t direct_count() const { return direct_.size(); }
  std::size_t top_node_count() const { return nodes_.size(); }
  /// The instance's world box as the top level holds it (padded).
  const BBox& instance_box(std::size_t i) const { return boxes_.at(i); }

  /// Closest hit in (ray.tmin, ray.tmax): on a hit writes `hit`, shortens
  /// ray.tmax to its t and returns true.
  bool intersect(Ray& ray, InstanceHit& hit, TraversalStats* stats = nullptr) const;
  /// Whether anything is hit in (ray.tmin, ray.tmax).
  bool occluded(const Ray& ray, TraversalStats* stats = nullptr) const;
  /// The same at `time` in [0, 1] of the shutter (the callers check it):
  /// each moving instance under its transform at that time, each mesh built
  /// for two ends at it. The calls above are these at time 0.
  bool intersect_at(Ray& ray, float time, InstanceHit& hit, TraversalStats* stats = nullptr) const;
  bool occluded_at(const Ray& ray, float time, TraversalStats* stats = nullptr) const;
  /// Batch forms, as Accel's (a hit shortens its ray; occluded[i] 1 or 0):
  /// up to kBatch rays at a time, each ray's candidate instances found in
  /// the top level first, then every instance's rays traced together
  /// through its mesh's batch call (the packets of bvh8 and sbvh), the
  /// instances nearest first, a ray skipping those it enters beyond its
  /// nearest hit so far; ray by ray above kBatchInstances instances.
  static constexpr std::size_t kBatch = 16;
  /// Above this many instances the batches go ray by ray: the candidates
  /// are found without the culling by nearer hits that a single ray's top
  /// traversal does. The toasters' raycast frames (5 instances) ran 1.4x
  /// faster in batches (0.25 against 0.36 s for 48 frames at 256x256),
  /// BART robots' (157 instances) 1.4x (1.42 against 2.02 s for 100
  /// frames), 2,000 marbles' 1.6x slower (0.93 against 0.58 s for 20 frames).
  static constexpr std::size_t kBatchInstances = 512;
  void intersect_batch(std::span<Ray> rays, std::span<InstanceHit> hits, TraversalStats* stats = nullptr) const;
  void occluded_batch(std::span<const Ray> rays, std::span<std::uint8_t> occluded, TraversalStats* stats = nullptr) const;

  /// The top level's bytes (nodes, instance list) plus every mesh's.
  MemoryStats memory() const;
  /// The two levels' SAH cost as the last build_top left it: the top tree's
  /// (an instance costing one K_I), plus each instance's mesh cost
  /// (Accel::sah_cost) weighted by its world box's area over the root's.
  double sah_cost() const { return sah_cost_; }

 private:
  static constexpr std::uint32_t kStill = ~0u;
  struct Placed {
    Affine to_object;  ///< At the shutter's open.
    std::uint32_t mesh;
    std::uint32_t moving = kStill;  ///< Its index in moving_, or kStill.
  };
  /// A moving instance: its motion and its inverses at the two ends.
  struct Moving {
    AffineMotion motion;
    Affine close_to_object;
  };
  struct Direct {
    std::uint32_t mesh, id;  ///< Its mesh, and its index among the caller's instances.
  };
  struct Mesh {
    std::unique_ptr<Accel> accel;
    MotionAccel* motion = nullptr;  ///< accel, where it was built for two ends.
    BBox box;  ///< Object space, from the last build or refit.
    bool built = false;
  };
  /// The ray in instance p's object space (the same parameter t).
  static Ray to_object(const Placed& p, const Ray& r) { return {p.to_object.point(r.org), r.tmin, p.to_object.vector(r.dir), r.tmax}; }
  /// The ray in instance p's object space at `time`; false where its
  /// transform at that time cannot be inverted (a scale through 0: the
  /// instance is flat then, and is not hit).
  bool to_object_at(const Placed& p, const Ray& r, float time, Ray& out) const;
  /// Mesh m's closest or any hit at `time`.
  static bool mesh_intersect(const Mesh& m, Ray& r, float time, Hit& h, TraversalStats* stats) {
    return m.motion ? m.motion->intersect_at(r, time, h, stats) : m.accel->intersect(r, h, stats);
  }
  static bool mesh_occluded(const Mesh& m, const Ray& r, float time, TraversalStats* stats) {
    return m.motion ? m.motion->occluded_at(r, time, stats) : m.accel->occluded(r, stats);
  }
  /// The top level's walk, shared by single rays and the batches' gathering:
  /// leaf(first instance slot, entry) for each leaf slot entered before
  /// t_cull, which it may shorten (closest hit), returning true to stop.
  template <bool AnyHit, bool Watertight, class Leaf>
  bool walk_top(const Ray& ray, const float& t_cull, const bool& found, Leaf&& leaf, TraversalStats* stats) const;
  template <bool AnyHit, bool Watertight>
  bool traverse(std::conditional_t<AnyHit, const Ray, Ray>& ray, float time, InstanceHit* hit, TraversalStats* stats) const;
  /// A batch's candidates: per instance slot (of instances_) the rays that
  /// enter its box (bit j: ray j), each one's entry distance (entry[slot *
  /// kBatch + j]) and the nearest; the slots touched.
  struct Gather {
    std::vector<std::uint32_t> rays;
    std::vector<float> nearest, entry;
    std::vector<std::uint32_t> touched;
  };
  /// The top level walked once for the batch: each node's children tested
  /// for every ray that entered it (no order: gather sorts the slots).
  template <bool Watertight>
  void collect(const Ray* rays, std::size_t n, std::uint32_t active, Gather& g, TraversalStats* stats) const;
  /// The candidates of rays[0, n) (n <= kBatch; those whose bit `active`
  /// has), the touched slots nearest
  /// first; the caller clears each touched slot's rays after use.
  void gather(const Ray* rays, std::size_t n, std::uint32_t active, Gather& g, TraversalStats* stats) const;
  /// Slot's gathered rays, but those skip(j) names, into its object space
  /// (local, their batch indices in index); clears the slot; returns how many.
  template <class Skip>
  std::size_t take_rays(Gather& g, std::uint32_t slot, const Ray* rays, Ray* local, std::uint32_t* index, Skip&& skip) const;

  std::string bottom_;
  std::vector<Mesh> meshes_;
  std::vector<Placed> instances_;       ///< In the top leaves' order (leaf slots index it).
  std::vector<Moving> moving_;          ///< The moving instances (Placed::moving).
  std::vector<Direct> direct_;          ///< The identity instances, outside the top level.
  std::vector<std::uint32_t> ids_;      ///< instances_[k] is the caller's instance ids_[k].
  std::vector<BBox> boxes_;             ///< By the caller's instance index.
  AlignedVector<Bvh8Node> nodes_;       ///< The top level (leaf slots: kLeafBit | first, packs = count).
  BBox box_;
  bool watertight_ = false;
  double sah_cost_ = 0;
  BinaryTree tree_;                     ///< The last top build's binary tree (memory reused).
  WideTree<Bvh8Node::kWidth> wide_;
  BuildScratch scratch_;
};

/// The world box of `object` under `to_world`: its eight corners
/// transformed, padded outward by 2^-16 of the box's size plus 2^-20 of its
/// largest coordinate, which covers the rounding of the rays' object-space
/// copies (each coordinate a few ulps of the values it is made of, grown by
/// the transform's condition).
BBox world_box(const BBox& object, const Affine& to_world);
/// The same for an instance that moves: its box over the whole shutter (AffineMotion::sweep), padded alike.
BBox world_box(const BBox& object, const AffineMotion& motion);

/// The scene as one soup: every instance's triangles transformed to the
/// world, instance after instance (the flattened scene of --flatten, and
/// the tests' reference).
std::vector<Triangle> flatten(std::span<const SceneView> meshes, std::span<const InstanceView> instances);

}  // namespace atracer
