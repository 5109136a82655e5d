#include "atracer/accel/two_level/instanced_accel.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <utility>

#include "atracer/core/affine_motion.h"
#include "atracer/core/motion.h"
#include "atracer/util/error.h"
#ifdef ATRACER_HAVE_EMBREE
#include "atracer/accel/embree/embree_instanced.h"
#endif

namespace atracer {
namespace {
std::shared_ptr<const Instancing> checked(std::shared_ptr<const Instancing> inst) {
  ATRACER_CHECK(inst != nullptr, "a two-level structure needs the scene's instances");
  return inst;
}
/// Counts a call's n world rays once (stats' rays, as any structure's):
/// each mesh's structure counted the rays that entered its instances, and
/// the count is set back to the world rays' as the call returns.
class WorldRays {
 public:
  WorldRays(TraversalStats* stats, std::size_t n) : stats_(stats), before_(stats ? stats->rays : 0), n_(n) {}
  WorldRays(const WorldRays&) = delete;
  WorldRays& operator=(const WorldRays&) = delete;
  ~WorldRays() {
#if defined(ATRACER_STATS) && ATRACER_STATS
    if (stats_) stats_->rays = before_ + n_;
#else
    (void)stats_, (void)before_, (void)n_;
#endif
  }

 private:
  TraversalStats* stats_;
  std::uint64_t before_;
  std::size_t n_;
};
}  // namespace

InstancedAccel::InstancedAccel(std::shared_ptr<const Instancing> instancing, const std::string& bottom)
    : inst_(checked(std::move(instancing))), two_(bottom), owners_(*inst_) {
  two_.set_mesh_count(inst_->meshes.size());
}

std::size_t InstancedAccel::frame_of(const SceneView& view) const {
  if (view.frame == SceneView::kNoFrame) throw Error("a two-level structure is built from a frame's view (FrameData::view)");
  return view.frame;
}

void InstancedAccel::transforms_at(std::size_t frame, float fraction, std::vector<Affine>& out) {
  inst_->transforms(frame, out);
  if (!(fraction > 0) || frame + 1 >= inst_->motion->frame_count()) return;
  inst_->transforms(frame + 1, following_);  // its own scratch: `out` may be next_
  for (std::size_t i = 0; i < out.size(); ++i) {
    try {
      out[i] = AffineMotion(out[i], following_[i], two_.mesh_pivot(inst_->instances[i].mesh)).at(fraction);
    } catch (const Error& e) {
      throw Error("frame " + std::to_string(frame) + ": instance " + std::to_string(i) + ": " + e.what());
    }
  }
}

void InstancedAccel::place(const SceneView& soup, std::size_t frame, bool moving, bool check, bool check_close) {
  placed_.resize(inst_->instances.size());
  for (std::size_t i = 0; i < placed_.size(); ++i) placed_[i] = {inst_->instances[i].mesh, transforms_[i]};
  if (moving) {
    placed_close_.resize(placed_.size());
    for (std::size_t i = 0; i < placed_.size(); ++i) placed_close_[i] = {inst_->instances[i].mesh, next_[i]};
  } else {
    placed_close_.clear();
  }
  two_.build_top(placed_, config_, placed_close_);
  sah_cost_ = two_.sah_cost();
  // The soup (which shading reads) and the instances must be the same
  // triangles: each instance's first vertex is checked against the soup's,
  // O(instances), so that a scene whose soup was changed without its
  // instances (an animation, a frame range) fails here and not in a picture.
  if (inst_->soupless) {
    // No soup to check against: the instances are the scene (its view's
    // InstancedFrame shades from the same meshes and transforms).
    if (soup.triangle_count() != 0) throw Error("frame " + std::to_string(frame) + ": a scene of instances alone has a soup");
    return;
  }
  if (soup.triangle_count() != inst_->instanced_triangles())
    throw Error("frame " + std::to_string(frame) + " has " + std::to_string(soup.triangle_count()) + " triangles, its instances " +
                std::to_string(inst_->instanced_triangles()));
  // With a shutter, at an end that is a frame itself (the soup between two
  // frames is lerped, the instances slerped: they differ there).
  if (!check) return;
  const std::vector<InstanceView>& at = check_close ? placed_close_ : placed_;
  for (std::size_t i = 0; i < at.size(); ++i) {
    const std::uint32_t m = at[i].mesh;
    const SceneView mesh = !moving || !inst_->mesh_deforms(m) ? mesh_frames_[m].view() : check_close ? mesh_close_[m].view() : mesh_open_[m].view();
    if (mesh.triangle_count() == 0) continue;
    // The first triangle's first vertex and the last triangle's other two.
    const auto last = static_cast<std::uint32_t>(mesh.triangle_count() - 1);
    const Triangle a = soup.triangle(inst_->soup_of(inst_->first_triangle[i])), b = soup.triangle(inst_->soup_of(inst_->first_triangle[i] + last));
    const Triangle ma = mesh.triangle(0), mb = mesh.triangle(last);
    const Affine& w = at[i].to_world;
    const Vec3 e = two_.instance_box(i).extent();
    for (const auto& [want, got] : {std::pair{a.p0, w.point(ma.p0)}, std::pair{b.p1, w.point(mb.p1)}, std::pair{b.p2, w.point(mb.p2)}}) {
      const float tol = 1e-4f * (std::max({e.x, e.y, e.z}) + std::max({std::fabs(want.x), std::fabs(want.y), std::fabs(want.z)})) + 1e-6f;
      if (!(std::fabs(want.x - got.x) <= tol && std::fabs(want.y - got.y) <= tol && std::fabs(want.z - got.z) <= tol))
        throw Error("frame " + std::to_string(frame) + ": instance " + std::to_string(i) + " is not where the scene's triangles are");
    }
  }
}

void InstancedAccel::build_static_meshes(const BuildConfig& config) {
  config.validate();
  // A static mesh keeps its structure from an earlier build with the same settings.
  const bool same = mesh_frames_.size() == inst_->meshes.size() && config.bins == config_.bins && config.max_leaf == config_.max_leaf &&
                    config.cost_traversal == config_.cost_traversal && config.cost_intersect == config_.cost_intersect &&
                    config.split == config_.split && config.sah_leaves == config_.sah_leaves && config.leaf_layout == config_.leaf_layout &&
                    config.watertight == config_.watertight && config.quality == config_.quality;
  if (!same) {
    // Every mesh unbuilt before the positions its structure may read (index
    // leaves) go: a build that throws part way then leaves no mesh over freed
    // memory, and the next build starts again from scratch.
    two_.set_mesh_count(0);
    two_.set_mesh_count(inst_->meshes.size());
    mesh_frames_.clear();
    mesh_frames_.reserve(inst_->meshes.size());
    for (const Scene& m : inst_->meshes) mesh_frames_.emplace_back(m, 0);
  }
  // Built once for the animation: spatial splits unless --quality says
  // otherwise (BuildQuality::automatic). A deforming mesh's builds take
  // automatic as medium, as every structure does.
  BuildConfig once = config;
  once.quality = resolve_quality(config.quality, true);
  for (std::size_t m = 0; m < inst_->meshes.size(); ++m) {
    if (inst_->mesh_deforms(m) || (same && two_.mesh_built(m))) continue;
    two_.build_mesh(m, mesh_frames_[m].view(), once);
    ++built_;
  }
  take_config(config);
  config_ = config;
}

void InstancedAccel::build(const SceneView& scene, const BuildConfig& config) {
  const std::size_t frame = frame_of(scene);
  motion_ = false;
  or_forget([&] {
    build_static_meshes(config);
    for (std::size_t m = 0; m < inst_->meshes.size(); ++m) {
      if (!inst_->mesh_deforms(m)) continue;
      mesh_frames_[m].load(inst_->meshes[m], frame);
      two_.build_mesh(m, mesh_frames_[m].view(), config);
      ++built_;
    }
    inst_->transforms(frame, transforms_);
    place(scene, frame, false);
  });
}

void InstancedAccel::refit(const SceneView& scene) {
  const std::size_t frame = frame_of(scene);
  if (mesh_frames_.size() != inst_->meshes.size() || motion_)
    throw Error("refit needs the topology of the last build without a shutter (refit before build?)");
  or_forget([&] {
    for (std::size_t m = 0; m < inst_->meshes.size(); ++m) {
      if (!inst_->mesh_deforms(m)) continue;
      mesh_frames_[m].load(inst_->meshes[m], frame);
      if (two_.mesh(m).supports_refit()) {
        two_.refit_mesh(m, mesh_frames_[m].view());
        ++refitted_;
      } else {
        two_.build_mesh(m, mesh_frames_[m].view(), config_);
        ++built_;
      }
    }
    inst_->transforms(frame, transforms_);
    place(scene, frame, false);
  });
}

void InstancedAccel::load_mesh_ends(const SceneView& open, const SceneView& close) {
  mesh_open_.resize(inst_->meshes.size());
  mesh_close_.resize(inst_->meshes.size());
  const double t_open = static_cast<double>(frame_of(open)) + static_cast<double>(open.fraction);
  const double t_close = static_cast<double>(frame_of(close)) + static_cast<double>(close.fraction);
  for (std::size_t m = 0; m < inst_->meshes.size(); ++m) {
    if (!inst_->mesh_deforms(m)) continue;
    mesh_open_[m].load(inst_->meshes[m], t_open, open.frame);
    mesh_close_[m].load(inst_->meshes[m], t_close, close.frame);
  }
}

void InstancedAccel::place_motion(const SceneView& open, const SceneView& close) {
  transforms_at(open.frame, open.fraction, transforms_);
  transforms_at(close.frame, close.fraction, next_);
  std::vector<AffineMotion> motions;
  motions.reserve(transforms_.size());
  for (std::size_t i = 0; i < transforms_.size(); ++i) {
    try {
      motions.emplace_back(transforms_[i], next_[i], two_.mesh_pivot(inst_->instances[i].mesh));
    } catch (const Error& e) {
      throw Error("frame " + std::to_string(open.frame) + ": instance " + std::to_string(i) + " over the shutter: " + e.what());
    }
  }
  if (order_of_.empty() && !inst_->soup_triangle.empty()) {
    order_of_.resize(inst_->soup_triangle.size());
    for (std::size_t k = 0; k < order_of_.size(); ++k) order_of_.at(inst_->soup_triangle[k]) = static_cast<std::uint32_t>(k);
  }
  // The soup is checked at an end that is a frame itself (between two
  // frames it is lerped, the instances slerped), against the instances there.
  if (open.fraction == 0) place(open, open.frame, true);
  else if (close.fraction == 0) place(close, close.frame, true, true, true);
  else place(open, open.frame, true, false);
  motions_ = std::move(motions);
}

void InstancedAccel::forget() noexcept {
  // Every mesh unbuilt and no top level: nothing left that reads positions
  // a failed load may have freed; the next build starts from scratch.
  motion_ = false;
  motions_.clear();
  mesh_frames_.clear();
  try {
    two_.set_mesh_count(0);
    two_.set_mesh_count(inst_->meshes.size());
    two_.build_top({}, config_);
  } catch (...) {  // out of memory making the empty structures: they stay unbuilt
  }
}

void InstancedAccel::build_motion(const SceneView& open, const SceneView& close, const BuildConfig& config) {
  (void)frame_of(open), (void)frame_of(close);
  check_motion_views(open, close);
  motion_ = false;  // until the top level is whole
  or_forget([&] {
    build_static_meshes(config);
    load_mesh_ends(open, close);
    for (std::size_t m = 0; m < inst_->meshes.size(); ++m) {
      if (!inst_->mesh_deforms(m)) continue;
      two_.build_mesh_motion(m, mesh_open_[m].view(), mesh_close_[m].view(), config);
      ++built_;
    }
    place_motion(open, close);
  });
  motion_ = true;
}

void InstancedAccel::refit_motion(const SceneView& open, const SceneView& close) {
  (void)frame_of(open), (void)frame_of(close);
  check_motion_views(open, close);
  if (!motion_) throw Error("refit_motion needs a build for a shutter (build_motion) first");
  or_forget([&] {
    load_mesh_ends(open, close);
    for (std::size_t m = 0; m < inst_->meshes.size(); ++m) {
      if (!inst_->mesh_deforms(m)) continue;
      if (two_.mesh(m).supports_refit()) {
        two_.refit_mesh_motion(m, mesh_open_[m].view(), mesh_close_[m].view());
        ++refitted_;
      } else {
        two_.build_mesh_motion(m, mesh_open_[m].view(), mesh_close_[m].view(), config_);
        ++built_;
      }
    }
    place_motion(open, close);
  });
}

bool InstancedAccel::intersect_at(Ray& ray, float time, Hit& hit, TraversalStats* stats) const {
  const WorldRays counted(stats, 1);
  InstanceHit h;
  if (!two_.intersect_at(ray, time, h, stats)) return false;
  hit = h.hit;
  hit.prim = inst_->soup_of(inst_->first_triangle[h.instance] + h.hit.prim);
  return true;
}

bool InstancedAccel::triangle_at(std::uint32_t prim, float time, Triangle& out) const {
  if (!motion_ || inst_->soupless || motions_.size() != inst_->instances.size()) return false;
  const std::uint32_t i = owners_.of(prim);
  const std::uint32_t k = (order_of_.empty() ? prim : order_of_.at(prim)) - inst_->first_triangle[i];
  const std::uint32_t m = inst_->instances[i].mesh;
  Triangle tri;
  if (inst_->mesh_deforms(m)) {
    const Triangle a = mesh_open_[m].view().triangle(k), b = mesh_close_[m].view().triangle(k);
    tri = {lerp_point(a.p0, b.p0, time), lerp_point(a.p1, b.p1, time), lerp_point(a.p2, b.p2, time)};
  } else {
    tri = mesh_frames_[m].view().triangle(k);
  }
  const Affine w = motions_[i].at(time);
  out = {w.point(tri.p0), w.point(tri.p1), w.point(tri.p2)};
  return true;
}

bool InstancedAccel::occluded_at(const Ray& ray, float time, TraversalStats* stats) const {
  const WorldRays counted(stats, 1);
  return two_.occluded_at(ray, time, stats);
}

bool InstancedAccel::intersect(Ray& ray, Hit& hit, TraversalStats* stats) const {
  const WorldRays counted(stats, 1);
  InstanceHit h;
  if (!two_.intersect(ray, h, stats)) return false;
  hit = h.hit;
  hit.prim = inst_->soup_of(inst_->first_triangle[h.instance] + h.hit.prim);
  return true;
}

bool InstancedAccel::occluded(const Ray& ray, TraversalStats* stats) const {
  const WorldRays counted(stats, 1);
  return two_.occluded(ray, stats);
}

void InstancedAccel::intersect_batch(std::span<Ray> rays, std::span<Hit> hits, TraversalStats* stats) const {
  thread_local std::vector<InstanceHit> found;
  found.assign(rays.size(), InstanceHit{});
  const WorldRays counted(stats, rays.size());
  two_.intersect_batch(rays, found, stats);
  for (std::size_t i = 0; i < rays.size(); ++i) {
    if (!found[i].valid()) continue;
    hits[i] = found[i].hit;
    hits[i].prim = inst_->soup_of(inst_->first_triangle[found[i].instance] + found[i].hit.prim);
  }
}

void InstancedAccel::occluded_batch(std::span<const Ray> rays, std::span<std::uint8_t> occluded, TraversalStats* stats) const {
  const WorldRays counted(stats, rays.size());
  two_.occluded_batch(rays, occluded, stats);
}

std::size_t InstancedAccel::node_count() const {
  std::size_t n = two_.top_node_count();
  for (std::size_t m = 0; m < two_.mesh_count(); ++m) n += two_.mesh(m).node_count();
  return n;
}

std::string InstancedAccel::describe() const {
  char buf[256];
  std::snprintf(buf, sizeof buf, "two levels: %zu instances under %zu 256-byte top nodes, over %zu meshes of ", two_.instance_count(),
                two_.top_node_count(), two_.mesh_count());
  std::string out = buf;
  out += two_.mesh_count() ? two_.mesh(0).describe() : two_.bottom_kind();
  if (two_.mesh_count() > 1) out += " (mesh 0; " + std::to_string(two_.mesh_count() - 1) + " more)";
  return out;
}

std::uint32_t InstancedAccel::instance_of(std::uint32_t triangle) const { return owners_.of(triangle); }

std::unique_ptr<Accel> make_scene_accel(std::shared_ptr<const Instancing> instancing, const std::string& name) {
  if (!instancing) return make_accel(name);
  if (name.rfind("embree", 0) != 0) return std::make_unique<InstancedAccel>(std::move(instancing), name);
#ifdef ATRACER_HAVE_EMBREE
  if (name == "embree" || name == "embree-low" || name == "embree-high")
    return std::make_unique<EmbreeInstancedAccel>(std::move(instancing), name == "embree-low"    ? EmbreeQuality::Low
                                                                         : name == "embree-high" ? EmbreeQuality::High
                                                                                                 : EmbreeQuality::Medium);
#endif
  return make_accel(name);  // its Error: unknown, or no Embree in this build
}

std::unique_ptr<Accel> make_scene_accel(const Scene& scene, const std::string& name) { return make_scene_accel(scene.instancing, name); }

}  // namespace atracer
