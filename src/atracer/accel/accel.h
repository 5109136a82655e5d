#pragma once
/// \file The interface every acceleration structure implements, and the
/// registry that makes one from its name. The renderer, the benchmarks and
/// the tests see structures only through this interface.
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "atracer/accel/config.h"
#include "atracer/core/ray.h"
#include "atracer/scene/scene.h"

namespace atracer {

class BlobReader;
class BlobWriter;

class Accel {
 public:
  virtual ~Accel() = default;
  Accel() = default;
  Accel(const Accel&) = delete;
  Accel& operator=(const Accel&) = delete;

  /// Registry name ("bvh", "brute", ...).
  virtual std::string name() const = 0;
  /// Builds from scratch for this frame's geometry.
  virtual void build(const SceneView& scene, const BuildConfig& config) = 0;
  /// Whether refit() updates the structure (false: refit rebuilds).
  virtual bool supports_refit() const { return true; }
  /// Updates for new vertex positions with the same topology as the last
  /// build, on the build's BuildConfig::threads threads (bvh: one sweep on
  /// one). Linear in nodes plus triangles; allocates nothing after the first
  /// refit (but its threads). The structures keep the vertex indices of
  /// their leaves from the first refit after a build or load, and read them
  /// again only when the view's index array is another one (address or
  /// size): an index array changed in place needs a build. Throws Error,
  /// leaving the structure as it was, for a view without the build's
  /// triangles or vertices.
  virtual void refit(const SceneView& scene) = 0;
  /// Closest hit in (ray.tmin, ray.tmax). On a hit, writes hit, sets
  /// ray.tmax = hit.t and returns true. Callers pass rays for which
  /// ray_is_traceable() holds (query and the camera check theirs); a back end
  /// that cannot trace another ray (Embree) reports it as a miss, never aborts.
  virtual bool intersect(Ray& ray, Hit& hit, TraversalStats* stats = nullptr) const = 0;
  /// Whether anything is hit in (ray.tmin, ray.tmax).
  virtual bool occluded(const Ray& ray, TraversalStats* stats = nullptr) const = 0;
  /// Batch forms: one dispatch per span of rays. The default loops.
  virtual void intersect_batch(std::span<Ray> rays, std::span<Hit> hits, TraversalStats* stats = nullptr) const;
  virtual void occluded_batch(std::span<const Ray> rays, std::span<std::uint8_t> occluded,
                              TraversalStats* stats = nullptr) const;

  /// Whether the last build asked for the watertight test (BuildConfig::watertight).
  bool watertight() const { return watertight_; }

  /// Saved structures (accel/serialize.h writes the header around these).
  /// Whether save() works: false for Embree, which cannot export its BVH.
  virtual bool supports_save() const { return false; }
  /// What the leaves of the last build or load keep (LeafLayout::index only
  /// where the structure honours BuildConfig::leaf_layout).
  virtual LeafLayout leaf_layout() const { return LeafLayout::copy; }
  /// The quality its tree was built (or loaded) with: high where it has spatial splits (bvh8 only).
  virtual BuildQuality tree_quality() const { return BuildQuality::medium; }
  /// Appends everything traversal and refit read; throws Error when unsupported.
  virtual void save(BlobWriter& out) const;
  /// Restores what save() wrote for `view` (the scene it was built for) with
  /// `config`, checking every index, the tree's shape and every triangle copy
  /// against the view, so that a corrupt or stale body is an Error and never a
  /// bad read. Throws Error when unsupported.
  virtual void load(BlobReader& in, const BuildConfig& config, const SceneView& view);

  virtual MemoryStats memory() const = 0;
  virtual std::size_t node_count() const = 0;
  /// One line: layout, node size, node and leaf counts, depth.
  virtual std::string describe() const = 0;
  /// The SAH cost of the tree as the last build or refit left it: the sum
  /// over nodes of area / root area x K_T (inner nodes) or x K_I x triangles
  /// (leaves). A refit computes it in its own sweep. 0 where not known (a
  /// structure that cannot refit, one loaded from a file). `-fpb auto`
  /// rebuilds when it has grown past --rebuild-threshold times its value
  /// after the last build.
  double sah_cost() const { return sah_cost_; }

 protected:
  /// What build() and load() keep of the configuration.
  void take_config(const BuildConfig& config) {
    watertight_ = config.watertight;
    threads_ = config.threads > 0 ? config.threads : 1;
    cost_traversal_ = config.cost_traversal;
    cost_intersect_ = config.cost_intersect;
  }
  bool watertight_ = false;  ///< Set by build() from BuildConfig::watertight.
  unsigned threads_ = 1;     ///< Set by build() from BuildConfig::threads; refit() uses as many.
  float cost_traversal_ = 1.0f, cost_intersect_ = 1.0f;  ///< The SAH's K_T and K_I, for sah_cost().
  double sah_cost_ = 0;
};

/// a.build(view, config), with running out of memory turned into an Error that
/// names the structure and the triangle count (instead of a bare std::bad_alloc).
void build_structure(Accel& a, const SceneView& view, const BuildConfig& config);

/// Makes a structure from its registry name or alias; throws Error for an
/// unknown name, listing the known ones.
std::unique_ptr<Accel> make_accel(const std::string& name);
/// Canonical names of every structure compiled in.
std::vector<std::string> accel_names();

}  // namespace atracer
