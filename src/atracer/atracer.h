#pragma once
/// \file atracer's public C++ API: the one header a program includes after
/// `find_package(atracer CONFIG REQUIRED)` and linking `atracer::atracer`.
///
///     #include <atracer/atracer.h>
///     atracer::Structure s("sbvh", vertices, triangles);     // build
///     atracer::Ray ray{{0, 0, -5}, 0.0f, {0, 0, 1}};
///     atracer::Hit hit;
///     if (s.intersect(ray, hit)) ...                          // hit.t, hit.prim, hit.u, hit.v
///     s.intersect(rays, hits);                                // a batch, on every core
///     s.refit(moved_vertices);                                // same topology, new positions
///     s.save("scene.ats");                                    // and Structure::load(...)
///
/// Everything here is plain data or a handle: the structures' SIMD layouts stay
/// inside the library, so a program compiled for any x86-64 level links it.
/// Every error is an atracer::Error (a std::runtime_error) with a message a
/// user can act on; nothing prints or exits.
#include <array>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "atracer/accel/config.h"
#include "atracer/core/ray.h"
#include "atracer/core/vec.h"
#include "atracer/util/error.h"
#include "atracer/version.h"

namespace atracer {

/// One triangle: three indices into the vertex array.
using Index3 = std::array<std::uint32_t, 3>;

/// The library's version, "MAJOR.MINOR.PATCH" (ATRACER_VERSION_STRING).
std::string version();

/// Names of every structure compiled in ("brute", "bvh", "sbvh", ..., and the
/// Embree ones when the library was built with Embree).
std::vector<std::string> structures();

/// A built acceleration structure over a triangle mesh. It keeps its own copy
/// of the vertices and triangles, so the caller's arrays may go away.
/// Const methods may be called from several threads at once. Every method of
/// a moved-from Structure throws Error("this Structure was moved from").
class Structure {
 public:
  /// Builds structure `name` (see structures()) over `triangles`, which index
  /// into `vertices`. config.threads: threads for builds and for the batch
  /// queries (0: every core; at most kMaxThreads). Throws Error for an unknown name, an index out
  /// of range, a non-finite vertex or a setting out of range.
  Structure(const std::string& name, std::span<const Vec3> vertices, std::span<const Index3> triangles,
            const BuildConfig& config = {});
  /// Loads a structure saved by save() (or `atracer build -o`) for the same
  /// vertices and triangles; much faster than building. Throws Error for a
  /// missing, truncated, corrupt or mismatched file (another mesh, another
  /// format version or SIMD width). The structure is refitted to `vertices`
  /// (linear time), so a forged file's boxes are never traced (the kd-tree,
  /// which cannot refit, checks its tree instead). `threads` as in config.threads.
  static Structure load(const std::string& path, std::span<const Vec3> vertices, std::span<const Index3> triangles,
                        unsigned threads = 0);

  Structure(Structure&&) noexcept;
  Structure& operator=(Structure&&) noexcept;
  ~Structure();

  /// New positions for the same triangles (an animation's next frame): refits
  /// the structure in linear time (the kd-tree and Embree rebuild).
  void refit(std::span<const Vec3> vertices);
  /// Writes the structure to `path` atomically (a versioned binary file).
  /// Throws Error for a structure that cannot be saved (Embree) or a write failure.
  void save(const std::string& path) const;

  /// Closest hit in (ray.tmin, ray.tmax): on a hit fills `hit`, sets
  /// ray.tmax = hit.t and returns true. A ray outside the range the triangle
  /// tests answer (README, "Coordinate range": a non-finite value, tmin < 0,
  /// tmin > tmax, a coordinate beyond +-1e12, a direction whose largest
  /// component is below 1e-3) throws Error naming what is wrong; it is never
  /// a silent miss.
  bool intersect(Ray& ray, Hit& hit) const;
  /// Whether anything is hit in (ray.tmin, ray.tmax); the same Error as intersect.
  bool occluded(const Ray& ray) const;
  /// Batches, traced on `threads` threads (0: the structure's setting; at most
  /// kMaxThreads). hits and occluded must be as long as rays. Throws Error
  /// for more threads, or when they are not,
  /// and, before tracing any, when a ray cannot be traced ("ray 7: tmin is negative ...").
  void intersect(std::span<Ray> rays, std::span<Hit> hits, unsigned threads = 0) const;
  void occluded(std::span<const Ray> rays, std::span<std::uint8_t> occluded, unsigned threads = 0) const;

  /// Motion blur (issue 47): structure `name` (bvh8, brute; embree,
  /// embree-low, embree-high with Embree) over triangles that move linearly
  /// from `open` (time 0) to `close` (time 1, as many vertices). Its rays
  /// carry a time in [0, 1] (the calls below); the calls without one trace
  /// at time 0. It cannot be saved. Throws Error for a structure without
  /// motion blur, or as the constructor does.
  static Structure motion_blur(const std::string& name, std::span<const Vec3> open, std::span<const Vec3> close,
                               std::span<const Index3> triangles, const BuildConfig& config = {});
  /// Whether it was made by motion_blur().
  bool moves() const;
  /// New positions at both ends (a motion-blur structure only); refit(v) is refit(v, v).
  void refit(std::span<const Vec3> open, std::span<const Vec3> close);
  /// Rays at a time (motion blur only: Error otherwise, and for a time outside [0, 1]).
  bool intersect(Ray& ray, float time, Hit& hit) const;
  bool occluded(const Ray& ray, float time) const;
  /// Batches of rays at times[i] (as long as rays).
  void intersect(std::span<Ray> rays, std::span<const float> times, std::span<Hit> hits, unsigned threads = 0) const;
  void occluded(std::span<const Ray> rays, std::span<const float> times, std::span<std::uint8_t> occluded,
                unsigned threads = 0) const;

  std::string name() const;
  /// One line: layout, node size, node and leaf counts, depth.
  std::string describe() const;
  MemoryStats memory() const;
  std::size_t node_count() const;
  std::size_t vertex_count() const;
  std::size_t triangle_count() const;
  /// The tree's SAH cost (K_T per node visited, K_I per triangle tested, by
  /// the ratio of box areas to the root's): what -fpb auto compares after a
  /// refit. 0 where it is not known (Embree, brute force).
  double sah_cost() const;
  /// The settings it was built with (threads resolved: never 0).
  const BuildConfig& config() const;

 private:
  struct Impl;
  explicit Structure(std::unique_ptr<Impl> impl);
  /// *impl_; throws Error when this Structure was moved from.
  Impl& impl() const;
  std::unique_ptr<Impl> impl_;
};

/// What one Animation::update did.
struct UpdateInfo {
  std::size_t frame = 0;
  bool rebuilt = true;   ///< a build (or an async tree swapped in); false: a refit
  std::string reason;    ///< the stats column rebuild_reason: "start", "gap", "period", "sah", "cost", "no-refit", "swap", "sah-async", or ""
  double sah_cost = 0;
  double update_ms = 0;
};

/// A scene's animation and one structure brought to each frame by a build or
/// a refit, with the render command's rules (StructureUpdater): a gap, a step
/// back or a wrap builds; `rebuild` is "auto" (refit, and build by `rule`:
/// "cost", the default, once the extra render time of the refitted trees
/// since the last build, as render() measures it, reaches that build's time;
/// "threshold", when the SAH cost passes `threshold` times the last build's;
/// the cost rule decides by the threshold until a frame has been rendered)
/// or a number N (build every N frames). Queries answer for the frame updated last. Not thread-safe
/// while updating; const methods may run from several threads.
class Animation {
 public:
  /// scene: a catalog name or a path (as load_mesh); frames: "" or "A:B";
  /// animate: "" or the command line's KIND[:N[:SEED]] ("deform"); flatten:
  /// trace one soup, as --flatten (else two levels where the scene knows its
  /// instances: the marbles). Throws Error.
  Animation(const std::string& scene, const std::string& structure = "bvh8", const std::string& rebuild = "auto",
            double threshold = 1.3, const std::string& frames = "", const std::string& animate = "",
            const std::string& scene_root = "", const BuildConfig& config = {}, const std::string& rule = "cost",
            bool flatten = false);
  Animation(Animation&&) noexcept;
  Animation& operator=(Animation&&) noexcept;
  ~Animation();

  std::size_t frame_count() const;
  /// Loads frame `frame` and builds or refits (the first update builds).
  UpdateInfo update(std::size_t frame);
  /// Whether a frame has been updated to, and which.
  bool has_frame() const;
  std::size_t current_frame() const;
  /// As Structure's batches, on the current frame (Error before the first update).
  void intersect(std::span<Ray> rays, std::span<Hit> hits, unsigned threads = 0) const;
  void occluded(std::span<const Ray> rays, std::span<std::uint8_t> occluded, unsigned threads = 0) const;
  /// The current frame with the scene's camera, through the structure it has
  /// (no new build): width x height linear RGB, row-major. mode: raycast,
  /// whitted, ao or path.
  std::vector<Vec3> render(unsigned width, unsigned height, const std::string& mode = "raycast", unsigned spp = 1,
                           unsigned threads = 0) const;
  std::string structure_name() const;
  /// Whether the structure has two levels (the scene's instances, not flattened).
  bool two_level() const;
  /// The instance a hit's triangle (Hit::prim, the scene's triangle number)
  /// belongs to; kInvalidId for a miss's prim and where the structure is one
  /// soup.
  std::uint32_t instance_of(std::uint32_t prim) const;

 private:
  struct Impl;
  Impl& impl() const;
  std::unique_ptr<Impl> impl_;
};

/// One frame of a scene file (.obj, .ply, .aff, a folder or pattern of OBJ
/// frames) or of a scene in the built-in catalog, as flat arrays.
struct Mesh {
  std::vector<Vec3> vertices;
  std::vector<Index3> triangles;
  std::size_t frame_count = 1;  ///< Frames the scene has (this is one of them).
};

/// Loads frame `frame` of a scene: a path, or a catalog name ("bunny",
/// "marbles", ...) resolved against `scene_root` (empty: $ATRACER_SCENE_ROOT,
/// else ../shared/scenes). A glTF file's frame k is at k / fps s (0: the
/// catalog's, else 30). Throws Error naming the file and line of a problem.
Mesh load_mesh(const std::string& path_or_name, std::size_t frame = 0, const std::string& scene_root = "", unsigned fps = 0);

}  // namespace atracer
