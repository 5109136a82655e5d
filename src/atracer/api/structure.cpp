// The public API (atracer/atracer.h) over the library's Accel registry,
// saved-structure format and scene loaders.
#include <algorithm>
#include <cmath>
#include <thread>

#include "atracer/accel/accel.h"
#include "atracer/accel/serialize.h"
#include "atracer/api/batch.h"
#include "atracer/atracer.h"
#include "atracer/scene/catalog.h"
#include "atracer/scene/instanced_frame.h"
#include "atracer/util/parallel.h"

namespace atracer {
namespace {

/// 0: every core (at most kMaxThreads); above kMaxThreads an Error, before
/// any thread starts (a huge count once started ~32k threads and threw).
unsigned resolve_threads(unsigned threads, const char* what) {
  if (threads > kMaxThreads)
    throw Error(std::string(what) + ": " + std::to_string(threads) + " threads is more than " + std::to_string(kMaxThreads) +
                " (kMaxThreads)");
  if (threads) return threads;
  return std::clamp(std::thread::hardware_concurrency(), 1u, kMaxThreads);
}

std::vector<std::uint32_t> flat_indices(std::span<const Index3> triangles, std::size_t vertices) {
  std::vector<std::uint32_t> flat;
  flat.reserve(triangles.size() * 3);
  for (std::size_t t = 0; t < triangles.size(); ++t)
    for (std::uint32_t i : triangles[t]) {
      if (i >= vertices)
        throw Error("triangle " + std::to_string(t) + " has vertex index " + std::to_string(i) + ", but there are " +
                    std::to_string(vertices) + " vertices");
      flat.push_back(i);
    }
  if (triangles.size() >= 0x7fffffffu) throw Error("too many triangles (" + std::to_string(triangles.size()) + ")");
  return flat;
}

/// The range FrameData checks a loaded frame against (positions_out_of_range):
/// beyond it the triangle tests miss or lose t, and a triangle's padded box
/// overflows to infinity (and its centre, which binning reads, to NaN).
void check_vertices(std::span<const Vec3> vertices) {
  if (const std::string bad = positions_out_of_range(vertices); !bad.empty()) throw Error(bad);
}

/// Throws Error unless ray i can be traced: a ray outside the range is never a silent miss.
void check_ray(const Ray& r, std::size_t i, bool batch) {
  if (const char* why = ray_untraceable_reason(r))
    throw Error(batch ? "ray " + std::to_string(i) + ": " + why : std::string("ray: ") + why);
}

}  // namespace

std::string version() { return ATRACER_VERSION_STRING; }

std::vector<std::string> structures() { return accel_names(); }

struct Structure::Impl {
  /// The structure's own copy of the mesh, checked (finite vertices, indices in range).
  Impl(std::span<const Vec3> v, std::span<const Index3> t) {
    check_vertices(v);
    indices = flat_indices(t, v.size());
    vertices.assign(v.begin(), v.end());
  }
  std::vector<Vec3> vertices;       ///< With motion blur: at the shutter's open.
  std::vector<Vec3> close;          ///< Motion blur: at the shutter's close; else empty.
  std::vector<std::uint32_t> indices;
  BuildConfig config;
  std::unique_ptr<Accel> accel;
  MotionAccel* motion = nullptr;    ///< accel, where it is a motion-blur structure.
  SceneView view() const { return {vertices, indices}; }
  SceneView close_view() const { return {close, indices}; }
};



Structure::Structure(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

Structure::Structure(const std::string& name, std::span<const Vec3> vertices, std::span<const Index3> triangles,
                     const BuildConfig& config) {
  // Checked in this order: the name, the settings, then the mesh.
  auto accel = make_accel(name);
  BuildConfig resolved = config;
  resolved.threads = resolve_threads(config.threads, "build");
  resolved.validate();
  impl_ = std::make_unique<Impl>(vertices, triangles);
  impl_->accel = std::move(accel);
  impl_->config = resolved;
  build_structure(*impl_->accel, impl_->view(), impl_->config);
}

Structure Structure::load(const std::string& path, std::span<const Vec3> vertices, std::span<const Index3> triangles,
                          unsigned threads) {
  const unsigned resolved = resolve_threads(threads, "load");
  auto impl = std::make_unique<Impl>(vertices, triangles);
  StructureFileInfo info;
  impl->accel = load_structure_file(path, impl->view(), &info);
  impl->config = info.config;
  impl->config.threads = resolved;
  return Structure(std::move(impl));
}

Structure::Structure(Structure&&) noexcept = default;
Structure& Structure::operator=(Structure&&) noexcept = default;
Structure::~Structure() = default;

Structure::Impl& Structure::impl() const {
  if (!impl_) throw Error("this Structure was moved from");
  return *impl_;
}

void Structure::refit(std::span<const Vec3> vertices) {
  Impl& m = impl();
  if (m.motion) {  // a motion-blur structure that stops moving
    refit(vertices, vertices);
    return;
  }
  if (vertices.size() != m.vertices.size())
    throw Error("refit needs " + std::to_string(m.vertices.size()) + " vertices (the built mesh's), got " +
                std::to_string(vertices.size()));
  check_vertices(vertices);
  std::copy(vertices.begin(), vertices.end(), m.vertices.begin());
  m.accel->refit(m.view());
}

void Structure::save(const std::string& path) const {
  const Impl& m = impl();
  if (m.motion) throw Error("a motion-blur structure cannot be saved (it is built from both ends of the shutter)");
  save_structure_file(path, *m.accel, m.view(), m.config);
}

bool Structure::intersect(Ray& ray, Hit& hit) const {
  const Accel& a = *impl().accel;
  check_ray(ray, 0, false);
  return a.intersect(ray, hit);
}

bool Structure::occluded(const Ray& ray) const {
  const Accel& a = *impl().accel;
  check_ray(ray, 0, false);
  return a.occluded(ray);
}

namespace {

/// Runs per_ray(i) for i in [0, n) in chunks of rays claimed by `threads`
/// workers (checked against kMaxThreads by the caller).
template <class PerRay>
void for_each_ray(std::size_t n, unsigned threads, const PerRay& per_ray) {
  constexpr std::size_t kChunk = 1024;  // rays per task: large enough to amortise the claim, small enough to balance
  parallel_for((n + kChunk - 1) / kChunk, threads, [&](std::size_t c, unsigned) {
    for (std::size_t i = c * kChunk; i < std::min(n, (c + 1) * kChunk); ++i) per_ray(i);
  });
}

}  // namespace

namespace {
/// The motion-blur structure behind `a` where `times` is given (checked
/// against the rays, each time in [0, 1]), else null.
/// The calls that take times: one a ray (none is a wrong count too), on a motion-blur structure.
void check_times(bool motion, std::size_t rays, std::size_t times) {
  if (times != rays) throw Error(std::to_string(rays) + " rays but " + std::to_string(times) + " times");
  if (!motion) throw Error("rays with times need a motion-blur structure (built with the mesh at the shutter's close)");
}
const MotionAccel* timed(const Accel& a, std::size_t rays, std::span<const float> times) {
  if (times.empty()) return nullptr;
  if (times.size() != rays) throw Error(std::to_string(rays) + " rays but " + std::to_string(times.size()) + " times");
  const auto* m = dynamic_cast<const MotionAccel*>(&a);
  if (!m) throw Error("rays with times need a motion-blur structure (built with the mesh at the shutter's close)");
  for (std::size_t i = 0; i < times.size(); ++i)
    if (!time_in_shutter(times[i])) throw Error("ray " + std::to_string(i) + ": its time " + std::to_string(times[i]) + " is not in [0, 1]");
  return m;
}
}  // namespace

void trace_intersect(const Accel& a, std::span<Ray> rays, std::span<Hit> hits, unsigned threads, std::span<const float> times) {
  if (hits.size() != rays.size())
    throw Error("intersect: " + std::to_string(rays.size()) + " rays but room for " + std::to_string(hits.size()) + " hits");
  for (std::size_t i = 0; i < rays.size(); ++i) check_ray(rays[i], i, true);  // before any is traced
  const MotionAccel* m = timed(a, rays.size(), times);
  for_each_ray(rays.size(), threads, [&](std::size_t i) {
    hits[i] = Hit{};
    if (m) m->intersect_at(rays[i], times[i], hits[i]);
    else a.intersect(rays[i], hits[i]);
  });
}

void trace_occluded(const Accel& a, std::span<const Ray> rays, std::span<std::uint8_t> occluded, unsigned threads,
                    std::span<const float> times) {
  if (occluded.size() != rays.size())
    throw Error("occluded: " + std::to_string(rays.size()) + " rays but room for " + std::to_string(occluded.size()) + " answers");
  for (std::size_t i = 0; i < rays.size(); ++i) check_ray(rays[i], i, true);
  const MotionAccel* m = timed(a, rays.size(), times);
  for_each_ray(rays.size(), threads, [&](std::size_t i) {
    occluded[i] = (m ? m->occluded_at(rays[i], times[i]) : a.occluded(rays[i])) ? 1 : 0;
  });
}

unsigned resolve_api_threads(unsigned threads, const char* what) { return resolve_threads(threads, what); }

unsigned batch_threads(unsigned threads, unsigned otherwise, const char* what) {
  return threads ? resolve_threads(threads, what) : otherwise;
}

void Structure::intersect(std::span<Ray> rays, std::span<Hit> hits, unsigned threads) const {
  const Impl& m = impl();
  trace_intersect(*m.accel, rays, hits, batch_threads(threads, m.config.threads, "intersect"));
}

void Structure::occluded(std::span<const Ray> rays, std::span<std::uint8_t> occluded, unsigned threads) const {
  const Impl& m = impl();
  trace_occluded(*m.accel, rays, occluded, batch_threads(threads, m.config.threads, "occluded"));
}

Structure Structure::motion_blur(const std::string& name, std::span<const Vec3> open, std::span<const Vec3> close,
                                 std::span<const Index3> triangles, const BuildConfig& config) {
  auto accel = make_motion_accel(name);
  BuildConfig resolved = config;
  resolved.threads = resolve_threads(config.threads, "build");
  resolved.validate();
  if (close.size() != open.size())
    throw Error("motion blur: " + std::to_string(open.size()) + " vertices at the shutter's open but " + std::to_string(close.size()) +
                " at its close");
  auto impl = std::make_unique<Impl>(open, triangles);
  check_vertices(close);
  impl->close.assign(close.begin(), close.end());
  impl->config = resolved;
  try {
    accel->build_motion(impl->view(), impl->close_view(), resolved);
  } catch (const std::bad_alloc&) {
    throw Error(name + ": out of memory building the motion-blur structure for " + std::to_string(triangles.size()) + " triangles");
  }
  impl->motion = accel.get();
  impl->accel = std::move(accel);
  return Structure(std::move(impl));
}

bool Structure::moves() const { return impl().motion != nullptr; }

void Structure::refit(std::span<const Vec3> open, std::span<const Vec3> close) {
  Impl& m = impl();
  if (!m.motion) throw Error("refit with two vertex arrays needs a motion-blur structure (Structure::motion_blur)");
  if (open.size() != m.vertices.size() || close.size() != m.vertices.size())
    throw Error("refit needs " + std::to_string(m.vertices.size()) + " vertices at each end (the built mesh's), got " +
                std::to_string(open.size()) + " and " + std::to_string(close.size()));
  check_vertices(open);
  check_vertices(close);
  std::copy(open.begin(), open.end(), m.vertices.begin());
  std::copy(close.begin(), close.end(), m.close.begin());
  m.motion->refit_motion(m.view(), m.close_view());
}

bool Structure::intersect(Ray& ray, float time, Hit& hit) const {
  const Impl& m = impl();
  check_ray(ray, 0, false);
  return timed(*m.accel, 1, std::span<const float>(&time, 1))->intersect_at(ray, time, hit);
}

bool Structure::occluded(const Ray& ray, float time) const {
  const Impl& m = impl();
  check_ray(ray, 0, false);
  return timed(*m.accel, 1, std::span<const float>(&time, 1))->occluded_at(ray, time);
}

void Structure::intersect(std::span<Ray> rays, std::span<const float> times, std::span<Hit> hits, unsigned threads) const {
  const Impl& m = impl();
  check_times(m.motion != nullptr, rays.size(), times.size());
  trace_intersect(*m.accel, rays, hits, batch_threads(threads, m.config.threads, "intersect"), times);
}

void Structure::occluded(std::span<const Ray> rays, std::span<const float> times, std::span<std::uint8_t> occluded,
                         unsigned threads) const {
  const Impl& m = impl();
  check_times(m.motion != nullptr, rays.size(), times.size());
  trace_occluded(*m.accel, rays, occluded, batch_threads(threads, m.config.threads, "occluded"), times);
}

std::string Structure::name() const { return impl().accel->name(); }
std::string Structure::describe() const { return impl().accel->describe(); }
MemoryStats Structure::memory() const { return impl().accel->memory(); }
std::size_t Structure::node_count() const { return impl().accel->node_count(); }
std::size_t Structure::vertex_count() const { return impl().vertices.size(); }
double Structure::sah_cost() const { return impl().accel->sah_cost(); }
std::size_t Structure::triangle_count() const { return impl().indices.size() / 3; }
const BuildConfig& Structure::config() const { return impl().config; }

Mesh load_mesh(const std::string& path_or_name, std::size_t frame, const std::string& scene_root, unsigned fps) {
  LoadOptions options;
  if (fps) options.fps = fps;
  Scene scene = load_named_or_path(path_or_name, scene_root, options);
  flatten_instances(scene);  // the world's triangles (a scene of instances alone stores none)
  const FrameData data(scene, frame);  // checks the frame
  Mesh mesh;
  mesh.frame_count = scene.frame_count();
  mesh.vertices.assign(data.view().positions.begin(), data.view().positions.end());
  const SceneView view = data.view();  // the frame's triangles (a scene's topology may change)
  mesh.triangles.resize(view.triangle_count());
  for (std::size_t t = 0; t < mesh.triangles.size(); ++t)
    mesh.triangles[t] = {view.indices[3 * t], view.indices[3 * t + 1], view.indices[3 * t + 2]};
  return mesh;
}

}  // namespace atracer
