#pragma once
/// \file The animation layer: one scene's structure, brought to each frame by
/// a build or a refit as a RebuildPolicy says. The render command, its MPI
/// ranks, the viewer, bench and Python's Animation all update through it.
#include <cstddef>
#include <functional>
#include <future>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/accel/motion_accel.h"
#include "atracer/anim/rebuild_policy.h"
#include "atracer/anim/shutter.h"
#include "atracer/scene/scene.h"

namespace atracer {

class Executor;  // util/parallel.h


/// What one update did.
struct UpdateStats {
  std::size_t frame = 0;  ///< The scene's frame (0-based).
  bool rebuilt = true;    ///< true: a build (or a swap); false: a refit.
  RebuildReason reason = RebuildReason::none;
  double sah_cost = 0;    ///< Accel::sah_cost() after the update (0: not known).
  double update_ms = 0;
  MemoryStats memory;
  std::size_t node_count = 0;
  std::size_t triangles = 0;
  /// Meshes built and refitted by the update: a soup is one mesh; a
  /// two-level structure counts its meshes (a static one is built once, a
  /// rigid instance's mesh neither built nor refitted).
  std::size_t meshes_built = 0, meshes_refitted = 0;
};

/// Milliseconds on some monotonic clock (a test passes a fake one).
using UpdateClock = std::function<double()>;

/// One scene's structure and the frame it was last updated to.
///
/// update(f) loads frame f and builds:
///  - at the first update, or when `fresh` (a chunk's first frame), reason start;
///  - when f does not follow the frame updated last (a jump, a backwards step,
///    a wrap to frame 0), reason gap;
///  - when the frame's triangles are not those of the last build's frame
///    (Scene::topologies: vertices, faces or their order changed), topology;
///  - with Rule::every, every N frames after the last build (period);
///  - when the structure cannot refit (no-refit).
/// Otherwise it refits, and then, with an automatic rule:
///  - Rule::threshold: builds when the SAH cost passed `threshold` times the
///    cost right after the last build (sah);
///  - Rule::cost (ski rental): builds once the extra render time the refitted
///    trees cost since the last build (each frame's render_ms, given by
///    record_render_ms, less the first one after the build) has reached that
///    build's own time (cost): within 2x of the best schedule in hindsight.
///    Until render times are given it decides as Rule::threshold.
/// With async, an automatic rule's build runs on a worker thread over its own
/// copy of the frame (the frame keeps the refitted tree, reason sah-async);
/// the worker's tree, refitted to a later frame, replaces it there (swap):
/// exactly async_lag frames later (waiting if need be) or, with lag 0, at the
/// first update that finds the worker done.
class StructureUpdater {
 public:
  /// With `shutter` on (--shutter), the structure is `structure`'s motion
  /// blur (make_motion_accel; for a scene with instances and bvh8 or brute,
  /// the two levels, InstancedAccel, whose build_motion blurs the instances'
  /// transforms), built and refitted for each frame's shutter open and close
  /// (ShutterFrames), by the same rules; Error for a scene of instances
  /// alone (no soup to shade from) and for an async policy.
  StructureUpdater(const Scene& scene, const std::string& structure, const BuildConfig& build,
                   const RebuildPolicy& policy, UpdateClock clock = {}, Shutter shutter = {});
  StructureUpdater(const StructureUpdater&) = delete;
  StructureUpdater& operator=(const StructureUpdater&) = delete;
  ~StructureUpdater();

  UpdateStats update(std::size_t frame, bool fresh = false);
  /// The render time of the frame updated last (Rule::cost weighs it).
  void record_render_ms(double ms);

  const Accel& accel() const { return *accel_; }
  const FrameData& frame_data() const { return frame_; }
  /// With a shutter: the motion-blur structure (accel() itself) and the
  /// frame's shutter ends; else null.
  const MotionAccel* motion() const { return motion_; }
  const ShutterFrames* shutter_frames() const { return shutter_.get(); }
  /// What the frame updated last is rendered with: its view, or with a
  /// shutter the view at the shutter's open.
  SceneView view() const { return shutter_ ? shutter_->open() : frame_.view(); }
  const Scene& scene() const { return scene_; }
  const RebuildPolicy& policy() const { return policy_; }
  std::optional<std::size_t> current_frame() const { return current_; }

  /// The builds of one uninterrupted run over frames 0..todo.back(), for a
  /// job that does not run so (chunks on MPI ranks or --chunk, --resume):
  /// Rule::every's are known at once (frame 0 start, every N-th period); an
  /// automatic rule's come from running those updates in order without
  /// rendering. Once planned, a frame reached fresh or after a gap gets the
  /// tree that run has there: built at the last planned build at or before it
  /// (for a swap, at the frame the worker was given) and refitted to it, with
  /// that run's reason, so every row equals an uninterrupted run's but for the
  /// timings. Returns where chunks should start (the planned builds in `todo`;
  /// empty for Rule::every, whose periods are the chunks). Nothing is planned
  /// with Rule::cost or async lag 0 (timing decides them) or for a structure
  /// that cannot refit. Resets the updater.
  std::vector<std::size_t> plan(const std::vector<std::size_t>& todo);
  /// How a planned build gets its tree: the reason its row names, and the
  /// frame whose positions are built (the frame itself, or for a swap the frame
  /// the worker built for).
  struct PlannedBuild {
    RebuildReason reason = RebuildReason::start;
    std::size_t build_frame = 0;
  };
  /// The planned builds a run of frames [first, last] needs: the last one at
  /// or before `first`, and those after it up to `last` (what rank 0 sends with a chunk).
  std::vector<std::pair<std::size_t, PlannedBuild>> planned_for(std::size_t first, std::size_t last) const;
  void set_planned(std::size_t frame, const PlannedBuild& b) { planned_[frame] = b; }
  /// With async: the planned frames whose refit started a worker, and the one
  /// a rank needs for [first, last] (rank 0 sends it with a chunk).
  std::vector<std::size_t> planned_async_for(std::size_t first, std::size_t last) const;
  void set_planned_async(std::size_t frame) { planned_async_.insert(frame); }

 private:
  struct Pending {
    std::future<std::pair<std::unique_ptr<Accel>, double>> tree;
    std::size_t frame = 0;
  };
  double now() const;
  void build_now();
  /// The refit to the frame loaded last (both shutter ends with a shutter).
  void refit_now();
  /// frame_ loaded with frame f, its on-demand frame sources on the build threads (LoopThreads).
  void load_frame(std::size_t f);
  /// The bookkeeping of a new tree (a build, a swap, or none yet: cost 0).
  void start_period(double built_cost);
  bool rebuild_due_after_refit() const;
  UpdateStats enter_planned(std::size_t built, const PlannedBuild& b, std::size_t f);
  void finish(UpdateStats& s, std::size_t f, double started);
  void start_async_build(std::size_t f);
  bool swap_due(std::size_t f) const;

  const Scene& scene_;
  std::string structure_;
  BuildConfig build_;
  RebuildPolicy policy_;
  UpdateClock clock_;
  std::unique_ptr<Accel> accel_;
  MotionAccel* motion_ = nullptr;           ///< accel_ where a shutter is on.
  std::unique_ptr<ShutterFrames> shutter_;  ///< The shutter's ends of the frame loaded last, or null.
  FrameData frame_;
  std::optional<std::size_t> current_;
  std::size_t since_build_ = 0;
  const FrameTopology* built_topology_ = nullptr;  ///< The triangles of the last build's frame (Scene::topology_at).
  double built_cost_ = 0;        ///< SAH cost right after the last build.
  double build_ms_ = 0;          ///< How long the last build took (Rule::cost).
  double base_render_ms_ = -1;   ///< Render time of the first frame after the last build (-1: not known).
  double decay_ms_ = 0;          ///< Extra render time since then (Rule::cost).
  /// The async worker's kept threads: its builds' loops run beside the
  /// frames' render loops on the shared executor, and would otherwise start
  /// threads for each loop. Declared before pending_, so that the worker is
  /// waited for before they stop.
  std::unique_ptr<Executor> worker_executor_;
  std::optional<Pending> pending_;
  std::map<std::size_t, PlannedBuild> planned_;
  std::set<std::size_t> planned_async_;  ///< Frames whose refit started a worker (sah-async) in the planned run.
};

}  // namespace atracer
