// Embree's two levels over a scene's instances (embree_instanced.h).
#include "atracer/accel/embree/embree_instanced.h"

#include <embree3/rtcore.h>

#include <algorithm>
#include <cstring>

#include "atracer/accel/embree/embree_device.h"
#include "atracer/util/error.h"

namespace atracer {

using namespace embree_detail;

struct EmbreeInstancedAccel::Impl : Device {
  struct Mesh {
    RTCScene scene = nullptr;
    RTCGeometry geometry = nullptr;  ///< Owned by the scene.
    float* vertices = nullptr;
    std::size_t vertex_count = 0;
    bool built = false;
  };
  std::vector<Mesh> meshes;
  std::vector<FrameData> frames;   ///< Each mesh's positions (as of its last build or refit).
  RTCScene top = nullptr;
  std::vector<RTCGeometry> instances;  ///< Held, by instance (null: an empty mesh's).
  std::vector<Affine> transforms;
  BuildConfig config;
  bool have_config = false;

  void release_top() {
    for (RTCGeometry g : instances)
      if (g) rtcReleaseGeometry(g);
    instances.clear();
    if (top) rtcReleaseScene(top);
    top = nullptr;
  }
  void release() {
    release_top();
    for (Mesh& m : meshes)
      if (m.scene) rtcReleaseScene(m.scene);
    meshes.clear();
    frames.clear();
    have_config = false;
  }
  ~Impl() { release(); }
};

EmbreeInstancedAccel::EmbreeInstancedAccel(std::shared_ptr<const Instancing> instancing, EmbreeQuality quality)
    : impl_(std::make_unique<Impl>()), inst_(std::move(instancing)), quality_(quality) {
  ATRACER_CHECK(inst_ != nullptr, "a two-level structure needs the scene's instances");
  owners_ = InstanceOwners(*inst_);
}
EmbreeInstancedAccel::~EmbreeInstancedAccel() = default;

std::string EmbreeInstancedAccel::name() const {
  switch (quality_) {
    case EmbreeQuality::Low: return "embree-low";
    case EmbreeQuality::High: return "embree-high";
    default: return "embree";
  }
}

std::size_t EmbreeInstancedAccel::frame_of(const SceneView& view) const {
  if (view.frame == SceneView::kNoFrame) throw Error("a two-level structure is built from a frame's view (FrameData::view)");
  if (inst_->soupless && view.triangle_count() != 0)
    throw Error("frame " + std::to_string(view.frame) + ": a scene of instances alone has a soup");
  if (!inst_->soupless && view.triangle_count() != inst_->instanced_triangles())
    throw Error("frame " + std::to_string(view.frame) + " has " + std::to_string(view.triangle_count()) + " triangles, its instances " +
                std::to_string(inst_->instanced_triangles()));
  return view.frame;
}

void EmbreeInstancedAccel::build(const SceneView& view, const BuildConfig& config) {
  config.validate();
  const std::size_t frame = frame_of(view);
  Impl& m = *impl_;
  if (!m.has_threads(config.threads)) {  // Embree takes its threads once, at rtcNewDevice
    m.release();
    m.open(config.threads);
  }
  const bool same = m.have_config && config.watertight == m.config.watertight && m.meshes.size() == inst_->meshes.size();
  if (!same) {
    m.release();
    m.meshes.resize(inst_->meshes.size());
    for (const Scene& s : inst_->meshes) m.frames.emplace_back(s, 0);
  }
  m.release_top();  // its instances point at the mesh scenes rebuilt below
  m.start(true);
  const RTCBuildQuality q = build_quality(quality_);
  const auto watertight = config.watertight ? RTC_SCENE_FLAG_ROBUST : RTC_SCENE_FLAG_NONE;
  for (std::size_t k = 0; k < inst_->meshes.size(); ++k) {
    Impl::Mesh& mesh = m.meshes[k];
    const bool deforms = inst_->mesh_deforms(k);
    if (same && !deforms && mesh.built) continue;  // a static mesh keeps its scene
    if (deforms) m.frames[k].load(inst_->meshes[k], frame);
    const SceneView v = m.frames[k].view();
    if (mesh.scene) rtcReleaseScene(mesh.scene);
    mesh = {};
    const bool refits = deforms && quality_ == EmbreeQuality::Low;
    mesh.scene = rtcNewScene(m.device);
    rtcSetSceneBuildQuality(mesh.scene, q);
    rtcSetSceneFlags(mesh.scene, static_cast<RTCSceneFlags>((refits ? RTC_SCENE_FLAG_DYNAMIC : 0) | watertight));
    if (v.triangle_count() > 0) {
      mesh.geometry = rtcNewGeometry(m.device, RTC_GEOMETRY_TYPE_TRIANGLE);
      rtcSetGeometryBuildQuality(mesh.geometry, refits ? RTC_BUILD_QUALITY_REFIT : q);
      mesh.vertex_count = v.positions.size();
      // Embree may read 16 bytes past a vertex: one spare vertex.
      mesh.vertices = static_cast<float*>(rtcSetNewGeometryBuffer(mesh.geometry, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                                                  3 * sizeof(float), mesh.vertex_count + 1));
      auto* idx = static_cast<unsigned*>(rtcSetNewGeometryBuffer(mesh.geometry, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                                                 3 * sizeof(unsigned), v.triangle_count()));
      if (!mesh.vertices || !idx) {
        rtcReleaseGeometry(mesh.geometry);
        m.release();
        throw Error("embree: cannot allocate the geometry buffers of mesh " + std::to_string(k) + " (" +
                    std::to_string(v.triangle_count()) + " triangles): out of memory (MemAvailable, ulimit -v, $ATRACER_MEMORY_LIMIT)");
      }
      std::memcpy(mesh.vertices, v.positions.data(), mesh.vertex_count * sizeof(Vec3));
      std::memcpy(idx, v.indices.data(), v.indices.size() * sizeof(unsigned));
      rtcCommitGeometry(mesh.geometry);
      rtcAttachGeometry(mesh.scene, mesh.geometry);
      rtcReleaseGeometry(mesh.geometry);  // the scene holds it
    }
    rtcCommitScene(mesh.scene);
    mesh.built = true;
    ++built_;
  }
  m.top = rtcNewScene(m.device);
  rtcSetSceneBuildQuality(m.top, RTC_BUILD_QUALITY_LOW);
  rtcSetSceneFlags(m.top, static_cast<RTCSceneFlags>(RTC_SCENE_FLAG_DYNAMIC | watertight));
  m.instances.assign(inst_->instances.size(), nullptr);
  for (std::size_t i = 0; i < inst_->instances.size(); ++i) {
    const std::uint32_t k = inst_->instances[i].mesh;
    if (inst_->meshes[k].triangle_count() == 0) continue;
    RTCGeometry g = rtcNewGeometry(m.device, RTC_GEOMETRY_TYPE_INSTANCE);
    rtcSetGeometryInstancedScene(g, m.meshes[k].scene);
    rtcSetGeometryTimeStepCount(g, 1);
    rtcAttachGeometryByID(m.top, g, static_cast<unsigned>(i));
    m.instances[i] = g;
  }
  take_config(config);
  m.config = config;
  m.have_config = true;
  try {
    m.check("the build of " + std::to_string(inst_->meshes.size()) + " meshes");
    place(frame);
  } catch (...) {
    m.release();  // a failed commit leaves scenes no ray may trace
    throw;
  }
}

void EmbreeInstancedAccel::refit(const SceneView& view) {
  const std::size_t frame = frame_of(view);
  Impl& m = *impl_;
  if (!m.top) throw Error("refit needs the topology of the last build (refit before build?)");
  m.start(true);
  for (std::size_t k = 0; k < inst_->meshes.size(); ++k) {
    if (!inst_->mesh_deforms(k)) continue;
    Impl::Mesh& mesh = m.meshes[k];
    m.frames[k].load(inst_->meshes[k], frame);
    const SceneView v = m.frames[k].view();
    if (mesh.geometry) {
      ATRACER_CHECK(v.positions.size() == mesh.vertex_count, "refit needs the topology of the last build");
      std::memcpy(mesh.vertices, v.positions.data(), mesh.vertex_count * sizeof(Vec3));
      rtcUpdateGeometryBuffer(mesh.geometry, RTC_BUFFER_TYPE_VERTEX, 0);
      rtcCommitGeometry(mesh.geometry);
    }
    rtcCommitScene(mesh.scene);  // a refit for embree-low, else a rebuild
    ++(quality_ == EmbreeQuality::Low ? refitted_ : built_);
  }
  try {
    m.check("the refit of the deforming meshes");
    place(frame);
  } catch (...) {
    m.release();
    throw;
  }
}

void EmbreeInstancedAccel::place(std::size_t frame) {
  Impl& m = *impl_;
  inst_->transforms(frame, m.transforms);
  for (std::size_t i = 0; i < m.instances.size(); ++i) {
    if (!m.instances[i]) continue;
    rtcSetGeometryTransform(m.instances[i], 0, RTC_FORMAT_FLOAT3X4_ROW_MAJOR, &m.transforms[i].m[0][0]);
    rtcCommitGeometry(m.instances[i]);
  }
  rtcCommitScene(m.top);
  m.check("the top level of " + std::to_string(m.instances.size()) + " instances at frame " + std::to_string(frame));
}

bool EmbreeInstancedAccel::intersect(Ray& ray, Hit& hit, TraversalStats* stats) const {
  ATRACER_COUNT(stats, rays, 1);
  if (!has_interval(ray) || !impl_->top) return false;
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  RTCRayHit rh;
  fill_ray(ray, rh.ray);
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
  rtcIntersect1(impl_->top, &ctx, &rh);
  if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID || !usable_t(rh.ray.tfar, ray.tmax)) return false;
  ray.tmax = rh.ray.tfar;
  hit = {rh.ray.tfar, inst_->soup_of(inst_->first_triangle[rh.hit.instID[0]] + rh.hit.primID), rh.hit.u, rh.hit.v};
  return true;
}

bool EmbreeInstancedAccel::occluded(const Ray& ray, TraversalStats* stats) const {
  ATRACER_COUNT(stats, rays, 1);
  if (!has_interval(ray) || !impl_->top) return false;
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  RTCRay r;
  fill_ray(ray, r);
  rtcOccluded1(impl_->top, &ctx, &r);
  return r.tfar < 0.0f;  // Embree sets tfar = -inf on a hit
}

void EmbreeInstancedAccel::intersect_batch(std::span<Ray> rays, std::span<Hit> hits, TraversalStats* stats) const {
  if (!impl_->top) {
    ATRACER_COUNT(stats, rays, rays.size());
    return;
  }
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  for (std::size_t base = 0; base < rays.size(); base += 16) {
    alignas(64) RTCRayHit16 rh;
    alignas(64) int valid[16];
    fill_packet(rays, base, rh.ray, valid);
    for (int k = 0; k < 16; ++k) {
      rh.hit.geomID[k] = RTC_INVALID_GEOMETRY_ID;
      rh.hit.instID[0][k] = RTC_INVALID_GEOMETRY_ID;
    }
    rtcIntersect16(valid, impl_->top, &ctx, &rh);
    for (int k = 0; k < 16 && base + k < rays.size(); ++k) {
      ATRACER_COUNT(stats, rays, 1);
      if (rh.hit.geomID[k] == RTC_INVALID_GEOMETRY_ID || !usable_t(rh.ray.tfar[k], rays[base + k].tmax)) continue;
      rays[base + k].tmax = rh.ray.tfar[k];
      hits[base + k] = {rh.ray.tfar[k], inst_->soup_of(inst_->first_triangle[rh.hit.instID[0][k]] + rh.hit.primID[k]), rh.hit.u[k],
                        rh.hit.v[k]};
    }
  }
}

void EmbreeInstancedAccel::occluded_batch(std::span<const Ray> rays, std::span<std::uint8_t> out, TraversalStats* stats) const {
  if (!impl_->top) {
    ATRACER_COUNT(stats, rays, rays.size());
    std::fill(out.begin(), out.begin() + static_cast<std::ptrdiff_t>(rays.size()), std::uint8_t{0});
    return;
  }
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  for (std::size_t base = 0; base < rays.size(); base += 16) {
    alignas(64) RTCRay16 r16;
    alignas(64) int valid[16];
    fill_packet(rays, base, r16, valid);
    rtcOccluded16(valid, impl_->top, &ctx, &r16);
    for (int k = 0; k < 16 && base + k < rays.size(); ++k) {
      ATRACER_COUNT(stats, rays, 1);
      out[base + k] = valid[k] && r16.tfar[k] < 0.0f ? 1 : 0;
    }
  }
}

MemoryStats EmbreeInstancedAccel::memory() const {
  return {static_cast<std::size_t>(std::max<std::ptrdiff_t>(0, impl_->bytes.load())), 0, 0};
}

std::string EmbreeInstancedAccel::describe() const {
  return name() + ": Intel Embree " + RTC_VERSION_STRING + " two levels (" + std::to_string(inst_->instances.size()) + " instances of " +
         std::to_string(inst_->meshes.size()) + " meshes, " + std::to_string(inst_->unique_triangles()) + " unique triangles)";
}

std::uint32_t EmbreeInstancedAccel::instance_of(std::uint32_t triangle) const { return owners_.of(triangle); }

}  // namespace atracer
