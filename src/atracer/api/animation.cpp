// atracer::Animation (atracer/atracer.h): the public face of the animation
// layer, a SceneRequest's scene and a StructureUpdater over it.
#include <algorithm>
#include <atomic>

#include "atracer/accel/two_level/instanced_accel.h"
#include "atracer/anim/updater.h"
#include "atracer/api/batch.h"
#include "atracer/atracer.h"
#include "atracer/render/integrators.h"
#include "atracer/render/renderer.h"
#include "atracer/scene/scene_request.h"
#include "atracer/util/parse.h"

namespace atracer {

struct Animation::Impl {
  std::unique_ptr<Scene> scene;  // the updater keeps a reference: its address must not move
  std::unique_ptr<StructureUpdater> updater;
  BuildConfig config;
  /// Whether the frame updated last has been rendered (record_render_ms); render() is const and may run on several threads.
  mutable std::atomic<bool> rendered{false};
};

Animation::Animation(const std::string& scene, const std::string& structure, const std::string& rebuild, double threshold,
                     const std::string& frames, const std::string& animate, const std::string& scene_root,
                     const BuildConfig& config, const std::string& rule, bool flatten)
    : impl_(std::make_unique<Impl>()) {
  auto accel = make_accel(structure);  // an unknown name first, before any loading
  const std::optional<RebuildPolicy::Rule> automatic = RebuildPolicy::automatic_rule(rule);
  if (!automatic) throw Error("rule: expected \"cost\" or \"threshold\", got " + quote_token(rule));
  const RebuildPolicy policy = RebuildPolicy::parse(rebuild, threshold, *automatic);
  impl_->config = config;
  impl_->config.threads = resolve_api_threads(config.threads, "threads");
  impl_->config.validate();
  SceneRequest r = SceneRequest::named_or_path(scene, scene_root);
  if (!frames.empty()) r.frames = FrameRange::parse(frames);
  if (!animate.empty()) r.animate = AnimationRequest::parse(animate);
  if (flatten) r.load.flatten = true;
  impl_->scene = std::make_unique<Scene>(load_scene(r));
  impl_->updater = std::make_unique<StructureUpdater>(*impl_->scene, structure, impl_->config, policy);
}

Animation::Animation(Animation&&) noexcept = default;
Animation& Animation::operator=(Animation&&) noexcept = default;
Animation::~Animation() = default;

Animation::Impl& Animation::impl() const {
  if (!impl_) throw Error("this Animation was moved from");
  return *impl_;
}

std::size_t Animation::frame_count() const { return impl().scene->frame_count(); }

UpdateInfo Animation::update(std::size_t frame) {
  Impl& m = impl();
  if (frame >= m.scene->frame_count())
    throw Error("frame " + std::to_string(frame) + " does not exist (the animation has " +
                std::to_string(m.scene->frame_count()) + " frames)");
  const UpdateStats s = m.updater->update(frame);
  m.rendered = false;
  return {s.frame, s.rebuilt, rebuild_reason_name(s.reason), s.sah_cost, s.update_ms};
}

bool Animation::has_frame() const { return impl().updater->current_frame().has_value(); }

std::size_t Animation::current_frame() const {
  const auto f = impl().updater->current_frame();
  if (!f) throw Error("the animation has not been updated to a frame yet (call update(frame) first)");
  return *f;
}

void Animation::intersect(std::span<Ray> rays, std::span<Hit> hits, unsigned threads) const {
  (void)current_frame();
  trace_intersect(impl().updater->accel(), rays, hits, batch_threads(threads, impl().config.threads, "intersect"));
}

void Animation::occluded(std::span<const Ray> rays, std::span<std::uint8_t> occluded, unsigned threads) const {
  (void)current_frame();
  trace_occluded(impl().updater->accel(), rays, occluded, batch_threads(threads, impl().config.threads, "occluded"));
}

std::vector<Vec3> Animation::render(unsigned width, unsigned height, const std::string& mode, unsigned spp,
                                    unsigned threads) const {
  const std::size_t f = current_frame();
  const Impl& m = impl();
  RenderSettings rs;
  rs.width = width;
  rs.height = height;
  rs.spp = spp;
  rs.threads = batch_threads(threads, m.config.threads, "render");
  rs.seed = f;
  rs.tonemap = default_tonemap(mode);
  rs.validate();
  const std::unique_ptr<Integrator> integrator = make_integrator(mode);
  const RenderContext ctx(m.updater->accel(), *m.scene, m.updater->frame_data().view(), m.scene->camera_at(f));
  RenderResult result = atracer::render(ctx, *integrator, rs);
  // The cost rule weighs the first render of each frame (a second one of the same frame is not the tree's decay).
  if (!m.rendered.exchange(true)) m.updater->record_render_ms(result.ms);
  return std::move(result.linear);
}

std::string Animation::structure_name() const { return impl().updater->accel().name(); }

bool Animation::two_level() const { return dynamic_cast<const TwoLevelAccel*>(&impl().updater->accel()) != nullptr; }

std::uint32_t Animation::instance_of(std::uint32_t prim) const {
  const auto* two = dynamic_cast<const TwoLevelAccel*>(&impl().updater->accel());
  if (!two || prim >= impl().scene->world_triangle_count()) return kInvalidId;
  return two->instance_of(prim);
}

}  // namespace atracer
