#include "atracer/anim/updater.h"

#include <algorithm>
#include <chrono>
#include <cmath>

#include "atracer/util/error.h"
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
  }
  return "";
}

void RebuildPolicy::validate() const {
  if (rule == Rule::every && every < 1) throw Error("rebuild policy: build every N frames needs N >= 1");
  if (!(threshold >= 1) || !std::isfinite(threshold))
    throw Error("rebuild policy: the threshold must be a finite number of at least 1");
  if (async && !automatic()) throw Error("rebuild policy: an async rebuild needs an automatic rule (auto)");
}

RebuildPolicy RebuildPolicy::parse(const std::string& rebuild, double threshold) {
  RebuildPolicy p;
  p.threshold = threshold;
  if (rebuild == "auto") p.rule = Rule::threshold;
  else p.every = parse_number<unsigned>(rebuild, "rebuild (a number of frames or 'auto')", 1, 1u << 30);
  p.validate();
  return p;
}

StructureUpdater::StructureUpdater(const Scene& scene, const std::string& structure, const BuildConfig& build,
                                   const RebuildPolicy& policy, UpdateClock clock)
    : scene_(scene), structure_(structure), build_(build), policy_(policy), clock_(std::move(clock)),
      accel_(make_accel(structure)), frame_(scene, 0) {
  policy_.validate();
}

StructureUpdater::~StructureUpdater() = default;

double StructureUpdater::now() const {
  if (clock_) return clock_();
  using namespace std::chrono;
  return duration<double, std::milli>(steady_clock::now().time_since_epoch()).count();
}

void StructureUpdater::build_now() {
  const double t0 = now();
  build_structure(*accel_, frame_.view(), build_);
  build_ms_ = now() - t0;
  built_cost_ = accel_->sah_cost();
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
  if (fresh)
    if (const auto b = planned(f)) return enter_planned(f, *b);
  const bool follows = current_ && *current_ + 1 == f;
  const std::size_t period = policy_.rule == RebuildPolicy::Rule::every ? policy_.every : 1;
  if (policy_.replay_periods && (fresh || !follows) && period > 1 && f % period != 0 && accel_->supports_refit()) {
    // A chunk or a --resume run that starts inside a -fpb period: build at
    // the period's first frame and refit up to f, as one process would have.
    (void)update(f - f % period, true);
    for (std::size_t g = f - f % period + 1; g < f; ++g) (void)update(g, false);
    fresh = false;
  }
  UpdateStats s;
  s.frame = f;
  frame_.load(scene_, f);
  const bool after = current_ && *current_ + 1 == f;
  const double started = now();
  using R = RebuildReason;
  R reason = !accel_->supports_refit() ? R::no_refit
             : fresh || !current_     ? R::start
             : !after                 ? R::gap
             : !policy_.automatic() && since_build_ >= policy_.every ? R::period
                                                                     : R::none;
  if (reason != R::none) pending_.reset();  // a build now: the worker's tree (waited for) is not needed
  bool async_started = false;
  if (reason == R::none && pending_ && swap_due(f)) {
    // --async-rebuild: the worker's tree, built for an earlier frame, refitted to this one.
    auto [tree, cost] = pending_->tree.get();  // rethrows the worker's error
    pending_.reset();
    accel_ = std::move(tree);
    accel_->refit(frame_.view());
    built_cost_ = cost;
    since_build_ = 0;
    base_render_ms_ = -1;
    decay_ms_ = 0;
    reason = R::swap;
  } else if (reason == R::none) {
    accel_->refit(frame_.view());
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
  s.triangles = scene_.triangle_count();
}

std::optional<StructureUpdater::PlannedBuild> StructureUpdater::planned(std::size_t f) const {
  const auto it = planned_.find(f);
  if (it == planned_.end()) return std::nullopt;
  return it->second;
}

UpdateStats StructureUpdater::enter_planned(std::size_t f, const PlannedBuild& b) {
  UpdateStats s;
  s.frame = f;
  pending_.reset();
  const double started = now();
  // The tree one process holds here: built for b.build_frame (this frame, or
  // for a swap the frame the worker was given), then refitted to this one.
  frame_.load(scene_, b.build_frame);
  build_now();
  if (b.build_frame != f) {
    frame_.load(scene_, f);
    accel_->refit(frame_.view());
  }
  s.rebuilt = true;
  s.reason = b.reason;
  finish(s, f, started);
  return s;
}

std::vector<std::size_t> StructureUpdater::plan_chunk_starts(const std::vector<std::size_t>& todo) {
  planned_.clear();
  std::vector<std::size_t> starts;
  if (!policy_.automatic() || policy_.rule == RebuildPolicy::Rule::cost || (policy_.async && policy_.async_lag == 0) ||
      !accel_->supports_refit())
    return starts;
  for (std::size_t i = 0; i < todo.size(); ++i) {
    const std::size_t f = todo[i];
    const std::size_t worker_frame = pending_ ? pending_->frame : f;
    const UpdateStats s = update(f, i == 0);
    if (!s.rebuilt) continue;
    starts.push_back(f);
    planned_[f] = {s.reason, s.reason == RebuildReason::swap ? worker_frame : f};
  }
  pending_.reset();  // the frames are rendered from the first again
  current_.reset();
  since_build_ = 0;
  built_cost_ = 0;
  base_render_ms_ = -1;
  decay_ms_ = 0;
  return starts;
}

void StructureUpdater::start_async_build(std::size_t f) {
  // The worker owns copies of what it reads: this frame's positions (frame_
  // moves on) and the settings.
  auto tree = std::async(std::launch::async, [data = frame_, name = structure_, config = build_] {
    std::unique_ptr<Accel> a = make_accel(name);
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
