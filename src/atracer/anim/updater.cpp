#include "atracer/anim/updater.h"

#include <algorithm>
#include <chrono>
#include <cmath>

#include "atracer/accel/two_level/instanced_accel.h"
#include "atracer/util/error.h"
#include "atracer/util/parallel.h"
#include "atracer/util/parse.h"

namespace atracer {

const char* rebuild_reason_name(RebuildReason r) {
  switch (r) {
    case RebuildReason::none: return "";
    case RebuildReason::start: return "start";
    case RebuildReason::gap: return "gap";
    case RebuildReason::period: return "period";
    case RebuildReason::sah: return "sah";
    case RebuildReason::no_refit: return "no-refit";
    case RebuildReason::async: return "sah-async";
    case RebuildReason::swap: return "swap";
    case RebuildReason::cost: return "cost";
    case RebuildReason::topology: return "topology";
  }
  return "";
}

void RebuildPolicy::validate() const {
  if (rule == Rule::every && every < 1) throw Error("rebuild policy: build every N frames needs N >= 1");
  if (!(threshold >= 1) || !std::isfinite(threshold))
    throw Error("rebuild policy: the threshold must be a finite number of at least 1");
  if (async && !automatic()) throw Error("rebuild policy: an async rebuild needs an automatic rule (auto)");
}

std::optional<RebuildPolicy::Rule> RebuildPolicy::automatic_rule(std::string_view name) {
  if (name == "cost") return Rule::cost;
  if (name == "threshold") return Rule::threshold;
  return std::nullopt;
}

RebuildPolicy RebuildPolicy::parse(const std::string& rebuild, double threshold, Rule automatic) {
  RebuildPolicy p;
  p.threshold = threshold;
  if (automatic == Rule::every) throw Error("rebuild: an automatic rule is threshold or cost");
  if (rebuild == "auto") p.rule = automatic;
  else p.every = parse_number<unsigned>(rebuild, "rebuild (a number of frames or 'auto')", 1, 1u << 30);
  p.validate();
  return p;
}

namespace {
std::unique_ptr<Accel> make_updated_accel(const Scene& scene, const std::string& structure, const Shutter& shutter,
                                          const RebuildPolicy& policy) {
  if (!shutter.on()) return make_scene_accel(scene, structure);
  shutter.validate();
  if (scene.instancing && scene.instancing->soupless)
    throw Error(scene.name, 0, "--shutter: a scene of instances alone (no soup to shade from) has no motion blur yet; load it as one soup (--flatten)");
  if (policy.async) throw Error("--shutter cannot be combined with --async-rebuild");
  // A scene's instances: atracer's two levels blur them (slerped transforms,
  // meshes built for both ends); Embree's motion blur takes the soup.
  if (scene.instancing && structure.rfind("embree", 0) != 0) {
    (void)make_motion_accel(structure);  // its Error for a structure without motion blur
    return make_scene_accel(scene, structure);
  }
  return make_motion_accel(structure);
}
}  // namespace

StructureUpdater::StructureUpdater(const Scene& scene, const std::string& structure, const BuildConfig& build,
                                   const RebuildPolicy& policy, UpdateClock clock, Shutter shutter)
    : scene_(scene), structure_(structure), build_(build), policy_(policy), clock_(std::move(clock)),
      accel_(make_updated_accel(scene, structure, shutter, policy)), frame_(scene, 0) {
  policy_.validate();
  if (shutter.on()) {
    motion_ = dynamic_cast<MotionAccel*>(accel_.get());
    ATRACER_CHECK(motion_ != nullptr, "a structure for --shutter is a MotionAccel");
    shutter_ = std::make_unique<ShutterFrames>(shutter);
  }
}

StructureUpdater::~StructureUpdater() = default;

double StructureUpdater::now() const {
  if (clock_) return clock_();
  using namespace std::chrono;
  return duration<double, std::milli>(steady_clock::now().time_since_epoch()).count();
}

void StructureUpdater::load_frame(std::size_t f) {
  const LoopThreads threads(build_.threads);
  frame_.load(scene_, f);
  if (shutter_) shutter_->load(scene_, f, &frame_);  // frame f itself is not loaded twice
}

void StructureUpdater::build_now() {
  const double t0 = now();
  if (motion_) {
    try {
      motion_->build_motion(shutter_->open(), shutter_->close(), build_);
    } catch (const std::bad_alloc&) {
      throw Error(motion_->name() + ": out of memory building the motion-blur structure for " +
                  std::to_string(frame_.view().triangle_count()) + " triangles (MemAvailable, ulimit -v, $ATRACER_MEMORY_LIMIT)");
    }
  } else {
    build_structure(*accel_, frame_.view(), build_);
  }
  built_topology_ = scene_.topology_at(frame_.frame());
  build_ms_ = now() - t0;
  start_period(accel_->sah_cost());
}

void StructureUpdater::refit_now() {
  if (motion_) motion_->refit_motion(shutter_->open(), shutter_->close());
  else accel_->refit(frame_.view());
}

void StructureUpdater::start_period(double built_cost) {
  built_cost_ = built_cost;
  since_build_ = 0;
  base_render_ms_ = -1;
  decay_ms_ = 0;
}

bool StructureUpdater::rebuild_due_after_refit() const {
  if (!policy_.automatic()) return false;
  if (policy_.rule == RebuildPolicy::Rule::cost && base_render_ms_ >= 0) return decay_ms_ >= build_ms_;
  return built_cost_ > 0 && accel_->sah_cost() > policy_.threshold * built_cost_;
}

void StructureUpdater::record_render_ms(double ms) {
  if (!(ms >= 0)) return;
  if (base_render_ms_ < 0) base_render_ms_ = ms;
  else decay_ms_ += std::max(0.0, ms - base_render_ms_);
}

UpdateStats StructureUpdater::update(std::size_t f, bool fresh) {
  const bool follows = current_ && *current_ + 1 == f;
  if ((fresh || !follows) && !planned_.empty()) {
    auto it = planned_.upper_bound(f);
    if (it != planned_.begin()) {
      --it;
      return enter_planned(it->first, it->second, f);
    }
  }
  UpdateStats s;
  s.frame = f;
  load_frame(f);
  const bool after = current_ && *current_ + 1 == f;
  const double started = now();
  using R = RebuildReason;
  R reason = !accel_->supports_refit() ? R::no_refit
             : fresh || !current_     ? R::start
             : !after                 ? R::gap
             : scene_.topology_at(f) != built_topology_ ? R::topology
             : !policy_.automatic() && since_build_ >= policy_.every ? R::period
                                                                     : R::none;
  if (reason != R::none) pending_.reset();  // a build now: the worker's tree (waited for) is not needed
  bool async_started = false;
  if (reason == R::none && pending_ && swap_due(f)) {
    // --async-rebuild: the worker's tree, built for an earlier frame, refitted to this one.
    auto [tree, cost] = pending_->tree.get();  // rethrows the worker's error
    pending_.reset();
    accel_ = std::move(tree);
    built_topology_ = scene_.topology_at(f);  // the worker's frame's (a change of topology drops a pending tree)
    accel_->refit(frame_.view());  // never with a shutter (no async policy)
    start_period(cost);
    reason = R::swap;
  } else if (reason == R::none) {
    refit_now();
    // An automatic rule: a refit that left the tree too costly is followed at
    // once by a build, so no frame renders with it; or, async, by a build on
    // a worker while frames go on.
    if (rebuild_due_after_refit()) {
      if (!policy_.async) reason = policy_.rule == RebuildPolicy::Rule::cost && base_render_ms_ >= 0 ? R::cost : R::sah;
      else if (!pending_) { start_async_build(f); async_started = true; }
    }
  }
  if (reason == R::swap) {
    s.rebuilt = true;
    s.reason = reason;
  } else if (reason != R::none) {
    build_now();
    s.rebuilt = true;
    s.reason = reason;
  } else {
    s.rebuilt = false;
    if (async_started) s.reason = R::async;
  }
  finish(s, f, started);
  return s;
}

void StructureUpdater::finish(UpdateStats& s, std::size_t f, double started) {
  s.sah_cost = accel_->sah_cost();
  ++since_build_;
  current_ = f;
  s.update_ms = now() - started;
  s.memory = accel_->memory();
  s.node_count = accel_->node_count();
  s.triangles = frame_.view().world_triangle_count();  // the frame's (a scene's topology may change)
  if (auto* two = dynamic_cast<TwoLevelAccel*>(accel_.get())) {
    std::tie(s.meshes_built, s.meshes_refitted) = two->take_mesh_counts();
  } else {
    s.meshes_built = s.rebuilt ? 1 : 0;
    s.meshes_refitted = s.rebuilt ? 0 : 1;
  }
}

std::vector<std::pair<std::size_t, StructureUpdater::PlannedBuild>> StructureUpdater::planned_for(std::size_t first,
                                                                                                 std::size_t last) const {
  std::vector<std::pair<std::size_t, PlannedBuild>> out;
  auto it = planned_.upper_bound(first);
  if (it != planned_.begin()) --it;
  for (; it != planned_.end() && it->first <= last; ++it) out.emplace_back(it->first, it->second);
  return out;
}

UpdateStats StructureUpdater::enter_planned(std::size_t built, const PlannedBuild& b, std::size_t f) {
  UpdateStats s;
  s.frame = f;
  pending_.reset();
  const double started = now();
  // The tree one uninterrupted run holds at f: built for b.build_frame (the
  // planned frame, or for a swap the frame the worker was given), refitted to f
  // (a refit depends only on the positions, not on the frames refitted before).
  load_frame(b.build_frame);
  build_now();
  if (b.build_frame != f) {
    load_frame(f);
    refit_now();
  }
  since_build_ = f - built;
  s.rebuilt = f == built;
  s.reason = f == built ? b.reason : RebuildReason::none;
  // A worker the planned run has running at f (started by the refit of frame a
  // after this build, swapping in at a + lag > f): started again here, for frame a.
  if (policy_.async && policy_.async_lag > 0) {
    auto a = planned_async_.upper_bound(f);
    if (a != planned_async_.begin() && *std::prev(a) > built && f < *std::prev(a) + policy_.async_lag) {
      const std::size_t from = *std::prev(a);
      load_frame(from);
      start_async_build(from);
      load_frame(f);
      if (from == f) s.reason = RebuildReason::async;
    }
  }
  finish(s, f, started);
  return s;
}

std::vector<std::size_t> StructureUpdater::planned_async_for(std::size_t first, std::size_t last) const {
  std::vector<std::size_t> out;
  auto it = planned_async_.upper_bound(first);
  if (it != planned_async_.begin()) --it;
  for (; it != planned_async_.end() && *it <= last; ++it) out.push_back(*it);
  return out;
}

std::vector<std::size_t> StructureUpdater::plan(const std::vector<std::size_t>& todo) {
  planned_.clear();
  planned_async_.clear();
  std::vector<std::size_t> starts;
  if (todo.empty() || !accel_->supports_refit() || policy_.rule == RebuildPolicy::Rule::cost ||
      (policy_.async && policy_.async_lag == 0))
    return starts;
  const std::size_t last = *std::max_element(todo.begin(), todo.end());
  if (policy_.rule == RebuildPolicy::Rule::every) {
    // update()'s rule: a build at the first frame, where the triangles
    // change, and every `every` frames after the last build.
    std::size_t since = 0;
    for (std::size_t f = 0; f <= last; ++f, ++since) {
      const bool changed = f > 0 && scene_.topology_at(f) != scene_.topology_at(f - 1);
      if (f == 0 || changed || since >= policy_.every) {
        planned_[f] = {f == 0 ? RebuildReason::start : changed ? RebuildReason::topology : RebuildReason::period, f};
        since = 0;
      }
    }
    return starts;
  }
  planned_async_.clear();
  std::map<std::size_t, PlannedBuild> builds;
  std::set<std::size_t> async_starts;
  for (std::size_t f = 0; f <= last; ++f) {
    const std::size_t worker_frame = pending_ ? pending_->frame : f;
    const UpdateStats s = update(f, f == 0);
    if (s.rebuilt) builds[f] = {s.reason, s.reason == RebuildReason::swap ? worker_frame : f};
    if (s.reason == RebuildReason::async) async_starts.insert(f);
  }
  planned_async_ = std::move(async_starts);
  pending_.reset();  // the frames are rendered from the first again
  current_.reset();
  start_period(0);
  planned_ = std::move(builds);
  for (const std::size_t f : todo)
    if (planned_.count(f)) starts.push_back(f);
  return starts;
}

void StructureUpdater::start_async_build(std::size_t f) {
  // The worker owns copies of what it reads: this frame's positions (frame_
  // moves on) and the settings.
  if (!worker_executor_) worker_executor_ = std::make_unique<Executor>();
  auto tree = std::async(std::launch::async, [data = frame_, inst = scene_.instancing, name = structure_, config = build_,
                                               ex = worker_executor_.get()] {
    const ExecutorScope scope(*ex);
    std::unique_ptr<Accel> a = make_scene_accel(inst, name);
    build_structure(*a, data.view(), config);
    const double cost = a->sah_cost();
    return std::pair<std::unique_ptr<Accel>, double>{std::move(a), cost};
  });
  pending_ = Pending{std::move(tree), f};
}

bool StructureUpdater::swap_due(std::size_t f) const {
  if (policy_.async_lag > 0) return f >= pending_->frame + policy_.async_lag;
  return pending_->tree.wait_for(std::chrono::seconds(0)) == std::future_status::ready;
}

}  // namespace atracer
