#include "atracer/render/renderer.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>
#include <numbers>
#include <optional>
#include <vector>

#include "atracer/anim/shutter.h"
#include "atracer/core/motion.h"
#include "atracer/render/integrators.h"
#include "atracer/render/local_light.h"
#include "atracer/scene/instanced_frame.h"
#include "atracer/util/error.h"
#include "atracer/util/memory.h"
#include "atracer/util/parallel.h"
#include "atracer/util/timer.h"

namespace atracer {

PinholeCamera::PinholeCamera(const Camera& c, unsigned width, unsigned height) : eye_(c.eye) {
  validate_camera(c, "camera (set one in a catalog, or the automatic camera of a scene this large cannot work)");
  const Vec3 w = normalize(c.eye - c.look_at);
  const Vec3 u = normalize(cross(c.up, w));
  const Vec3 v = cross(w, u);
  const float half_h = std::tan(0.5f * c.fov_y * std::numbers::pi_v<float> / 180.0f);
  const float half_w = half_h * static_cast<float>(width) / static_cast<float>(height);
  // Top-left corner of the image plane at distance 1; y grows downwards in pixels.
  lower_left_ = -w - u * half_w + v * half_h;
  du_ = u * (2 * half_w / static_cast<float>(width));
  dv_ = -v * (2 * half_h / static_cast<float>(height));
}

Ray PinholeCamera::ray(float x, float y) const {
  return Ray{eye_, 0.0f, lower_left_ + du_ * x + dv_ * y, kInfinity};
}

RenderContext::RenderContext(const Accel& a, const Scene& s, const SceneView& v, const Camera& c)
    : accel(a), scene(s), view(v), camera(c) {
  if (!view.material_ids.empty()) {
    material_ids = view.material_ids;
    texcoord_indices = view.texcoord_indices;
    texcoords = view.texcoords;
  } else {
    material_ids = scene.material_ids;
    texcoord_indices = scene.texcoord_indices;
    texcoords = scene.texcoords;
  }
  box = view.bounds();
  size_by_box();
}

void RenderContext::size_by_box() {
  const float extent = length(box.extent());
  diagonal = extent;
  const float magnitude = max_component(max(box.hi, -box.lo));
  epsilon = std::max(1e-5f * extent, 2e-6f * magnitude);
}

void RenderContext::set_motion(const MotionAccel& m, const SceneView& close_view, const Camera& close_cam) {
  motion = &m;
  close = close_view;
  close_camera = close_cam;
  box.extend(close.bounds());
  size_by_box();
}

void RenderContext::intersect_batch(std::span<Ray> rays, std::span<Hit> hits, TraversalStats* stats) const {
  if (!motion) return accel.intersect_batch(rays, hits, stats);
  for (std::size_t i = 0; i < rays.size(); ++i) motion->intersect_at(rays[i], time, hits[i], stats);
}

void RenderContext::occluded_batch(std::span<const Ray> rays, std::span<std::uint8_t> out, TraversalStats* stats) const {
  if (!motion) return accel.occluded_batch(rays, out, stats);
  for (std::size_t i = 0; i < rays.size(); ++i) out[i] = motion->occluded_at(rays[i], time, stats) ? 1 : 0;
}

namespace {
/// Triangle::normal() of the corners a, b, c, with the same roundings, from
/// their coordinates where they lie: a Triangle made GCC store the corners
/// to the stack and read them back at other offsets (failed store
/// forwarding), 12% of a raycast frame of the BART kitchen.
[[gnu::always_inline]] inline Vec3 facet_normal(const Vec3& a, const Vec3& b, const Vec3& c) {
  const float e1x = b.x - a.x, e1y = b.y - a.y, e1z = b.z - a.z;
  const float e2x = c.x - a.x, e2y = c.y - a.y, e2z = c.z - a.z;
  const Vec3 n{e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x};
  const float l = length(n);
  return l > 0 ? n / l : Vec3{0, 1, 0};
}
}  // namespace

Vec3 geometric_normal(const SceneView& view, std::uint32_t prim) {
  if (view.instanced) {
    const Triangle t = view.instanced->triangle(prim);
    return facet_normal(t.p0, t.p1, t.p2);
  }
  const std::uint32_t* i = &view.indices[3 * static_cast<std::size_t>(prim)];
  return facet_normal(view.positions[i[0]], view.positions[i[1]], view.positions[i[2]]);
}

Vec3 shading_normal(const SceneView& view, const Hit& hit, Vec3 ng) {
  if (view.instanced) return view.instanced->shading_normal(hit, ng);
  if (view.normal_indices.empty()) return ng;
  const std::uint32_t* ni = &view.normal_indices[3 * static_cast<std::size_t>(hit.prim)];
  if (ni[0] == kInvalidId || ni[1] == kInvalidId || ni[2] == kInvalidId) return ng;
  return shading_normal_towards(at_hit(hit, view.normals[ni[0]], view.normals[ni[1]], view.normals[ni[2]]), ng);
}

Vec3 geometric_normal(const RenderContext& ctx, std::uint32_t prim) {
  if (!ctx.motion) return geometric_normal(ctx.view, prim);
  if (Triangle t; ctx.motion->triangle_at(prim, ctx.time, t)) return facet_normal(t.p0, t.p1, t.p2);
  const std::uint32_t* i = &ctx.view.indices[3 * static_cast<std::size_t>(prim)];
  Vec3 p[3];
  for (int k = 0; k < 3; ++k) p[k] = lerp_point(ctx.view.positions[i[k]], ctx.close.positions[i[k]], ctx.time);
  return facet_normal(p[0], p[1], p[2]);
}

Vec3 shading_normal(const RenderContext& ctx, const Hit& hit, Vec3 ng) {
  const SceneView& view = ctx.view;
  if (!ctx.motion || view.normal_indices.empty() || ctx.close.normals.size() != view.normals.size())
    return shading_normal(view, hit, ng);
  const std::uint32_t* ni = &view.normal_indices[3 * static_cast<std::size_t>(hit.prim)];
  if (ni[0] == kInvalidId || ni[1] == kInvalidId || ni[2] == kInvalidId) return ng;
  Vec3 n[3];
  for (int k = 0; k < 3; ++k) n[k] = lerp_point(view.normals[ni[k]], ctx.close.normals[ni[k]], ctx.time);
  return shading_normal_towards(at_hit(hit, n[0], n[1], n[2]), ng);
}

Vec3 background(const Ray& ray) {
  const float y = ray.dir.y / length(ray.dir);
  return Vec3{0.10f, 0.12f, 0.16f} + Vec3{0.10f, 0.12f, 0.18f} * std::max(0.0f, y);
}

namespace {

/// The texture a hit's albedo reads and where (nullptr: the material's colour).
const Texture* texture_at(const std::vector<Material>& materials, std::span<const std::uint32_t> material_ids,
                          std::span<const std::uint32_t> texcoord_indices, std::span<const Vec2> texcoords, const Hit& hit, Vec2& uv) {
  const Material& m = materials[material_ids[hit.prim]];
  if (!m.diffuse_map || texcoord_indices.empty()) return nullptr;
  const std::uint32_t* ti = &texcoord_indices[3 * static_cast<std::size_t>(hit.prim)];
  uv = at_hit(hit, texcoords[ti[0]], texcoords[ti[1]], texcoords[ti[2]]);
  return m.diffuse_map.get();
}
const Texture* texture_at(const RenderContext& ctx, const Hit& hit, Vec2& uv) {
  if (const InstancedFrame* f = ctx.view.instanced) {
    const Material& m = ctx.scene.materials[f->material(hit.prim)];
    return m.diffuse_map && f->texcoord(hit, uv) ? m.diffuse_map.get() : nullptr;
  }
  return texture_at(ctx.scene.materials, ctx.material_ids, ctx.texcoord_indices, ctx.texcoords, hit, uv);
}

/// Starts the loads that shading a batch's hits makes (geometric_normal,
/// shading_normal, albedo_at), in three rounds: the triangles' index and
/// material lines; their vertices, normals and texture coordinates; their
/// texels. Shading then finds them in the cache: one hit after another, each
/// of those is a miss that waits for the one before (the index, then the
/// vertex), and they were a quarter of a raycast frame of the BART kitchen.
void prefetch_shading(const RenderContext& ctx, const CameraBatch& b) {
  const SceneView& view = ctx.view;
  if (view.instanced) return;  // found through the instances, one after another
  const bool normals = !view.normal_indices.empty(), texcoords = !ctx.texcoord_indices.empty();
  for (std::size_t i = 0; i < b.size; ++i) {
    if (!b.hit[i]) continue;
    const std::size_t p = b.hits[i].prim;
    __builtin_prefetch(&view.indices[3 * p]);
    __builtin_prefetch(&ctx.material_ids[p]);
    if (normals) __builtin_prefetch(&view.normal_indices[3 * p]);
    if (texcoords) __builtin_prefetch(&ctx.texcoord_indices[3 * p]);
  }
  for (std::size_t i = 0; i < b.size; ++i) {
    if (!b.hit[i]) continue;
    const std::size_t p = b.hits[i].prim;
    for (int k = 0; k < 3; ++k) __builtin_prefetch(&view.positions[view.indices[3 * p + k]]);
    if (normals)
      for (int k = 0; k < 3; ++k)
        if (const std::uint32_t n = view.normal_indices[3 * p + k]; n != kInvalidId) __builtin_prefetch(&view.normals[n]);
    if (texcoords)
      for (int k = 0; k < 3; ++k) __builtin_prefetch(&ctx.texcoords[ctx.texcoord_indices[3 * p + k]]);
  }
  if (!texcoords) return;
  for (std::size_t i = 0; i < b.size; ++i) {
    Vec2 uv;
    if (!b.hit[i]) continue;
    if (const Texture* t = texture_at(ctx, b.hits[i], uv)) t->prefetch(uv);
  }
}

}  // namespace

Vec3 albedo_at(const Scene& scene, const Hit& hit) {
  Vec2 uv;
  const Texture* t = texture_at(scene.materials, scene.material_ids, scene.texcoord_indices, scene.texcoords, hit, uv);
  return t ? t->sample(uv) : scene.materials[scene.material_ids[hit.prim]].diffuse;
}

Vec3 albedo_at(const RenderContext& ctx, const Hit& hit) {
  Vec2 uv;
  const Texture* t = texture_at(ctx, hit, uv);
  return t ? t->sample(uv) : material_at(ctx, hit).diffuse;
}

const Material& material_at(const RenderContext& ctx, const Hit& hit) {
  return ctx.scene.materials[ctx.view.instanced ? ctx.view.instanced->material(hit.prim) : ctx.material_ids[hit.prim]];
}

void Integrator::radiance_batch(const RenderContext& ctx, std::span<const Ray> rays, std::span<Rng> rngs,
                                std::span<Vec3> out, TraversalStats* stats) const {
  for (std::size_t i = 0; i < rays.size(); ++i) out[i] = radiance(ctx, rays[i], rngs[i], stats);
}

CameraBatch trace_camera_batch(const RenderContext& ctx, std::span<const Ray> rays, TraversalStats* stats) {
  ATRACER_CHECK(rays.size() <= CameraBatch::kMost, "trace_camera_batch: at most 16 rays");
  CameraBatch b;
  b.size = rays.size();
  std::copy(rays.begin(), rays.end(), b.traced);
  ctx.intersect_batch(std::span<Ray>(b.traced, b.size), std::span<Hit>(b.hits, b.size), stats);
  // A batch reports a hit by shortening the ray (and leaves a miss as it was).
  for (std::size_t i = 0; i < b.size; ++i) b.hit[i] = b.traced[i].tmax < rays[i].tmax;
  prefetch_shading(ctx, b);
  return b;
}

namespace {

/// The raycast integrator in two steps around its shadow ray, so that the
/// single-ray and the batch forms share every formula.
struct RaycastPoint {
  Vec3 albedo;
  float direct = 0;     ///< The light's Lambert term where the shadow ray is not blocked.
  bool shadow = false;  ///< Whether a shadow ray is needed (the light is in front).
};

/// The shading point of `hit`; writes its shadow ray to `shadow_ray` where
/// one is needed. (The ray is written where the batch keeps it rather than
/// copied out of the point: that copy read 16 bytes back from stores of
/// other sizes, a failed store forwarding at each hit.) Inlined, so that the
/// point itself is not returned through memory and read back the same way.
[[gnu::always_inline]] inline RaycastPoint raycast_point(const RenderContext& ctx, const Ray& ray, const Hit& hit, Ray& shadow_ray) {
  Vec3 ng = geometric_normal(ctx, hit.prim);
  if (dot(ng, ray.dir) > 0) ng = -ng;
  const Vec3 n = shading_normal(ctx, hit, ng);
  const Vec3 p = ray.org + ray.dir * hit.t;
  RaycastPoint s;
  s.albedo = albedo_at(ctx, hit);
  s.shadow = light_term(ctx.scene.light, p, n, ng, ctx.epsilon, s.direct, shadow_ray);
  return s;
}

Vec3 raycast_colour(const RenderContext& ctx, const RaycastPoint& s, bool lit) {
  return local_colour(ctx.scene.light, s.albedo, lit ? s.direct : 0.0f);
}

}  // namespace

Vec3 RaycastIntegrator::radiance(const RenderContext& ctx, Ray ray, Rng&, TraversalStats* stats) const {
  Hit hit;
  if (!ctx.intersect(ray, hit, stats)) return background(ray);
  Ray shadow_ray;
  const RaycastPoint s = raycast_point(ctx, ray, hit, shadow_ray);
  return raycast_colour(ctx, s, s.shadow && !ctx.occluded(shadow_ray, stats));
}

void RaycastIntegrator::radiance_batch(const RenderContext& ctx, std::span<const Ray> rays, std::span<Rng>,
                                       std::span<Vec3> out, TraversalStats* stats) const {
  constexpr std::size_t kMost = CameraBatch::kMost;
  const CameraBatch camera = trace_camera_batch(ctx, rays, stats);
  const std::size_t n = camera.size;
  RaycastPoint points[kMost];
  Ray shadows[kMost];
  std::uint8_t blocked[kMost];
  std::size_t of_shadow[kMost] = {}, shadow_count = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (!camera.hit[i]) continue;
    points[i] = raycast_point(ctx, rays[i], camera.hits[i], shadows[shadow_count]);
    if (points[i].shadow) of_shadow[shadow_count++] = i;
  }
  ctx.occluded_batch(std::span<const Ray>(shadows, shadow_count), std::span<std::uint8_t>(blocked, shadow_count), stats);
  bool lit[kMost] = {};
  for (std::size_t k = 0; k < shadow_count; ++k) lit[of_shadow[k]] = blocked[k] == 0;
  for (std::size_t i = 0; i < n; ++i)
    out[i] = camera.hit[i] ? raycast_colour(ctx, points[i], lit[i]) : background(rays[i]);
}

Rng pixel_time_rng(std::uint64_t seed, std::uint64_t pixel) { return pixel_rng(seed ^ 0x7368757474657221ULL, pixel); }

Rng pixel_rng(std::uint64_t seed, std::uint64_t pixel) {
  // SplitMix64 of (seed, pixel): independent streams for neighbouring pixels.
  std::uint64_t z = seed * 0x9e3779b97f4a7c15ULL + pixel + 0x632be59bd9b4e019ULL;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return Rng(z ^ (z >> 31), pixel);
}

void RenderSettings::validate() const {
  constexpr unsigned kMaxSide = 16384;
  if (width == 0 || height == 0 || width > kMaxSide || height > kMaxSide)
    throw Error("resolution must be between 1x1 and " + std::to_string(kMaxSide) + "x" + std::to_string(kMaxSide) +
                ", got " + std::to_string(width) + "x" + std::to_string(height));
  if (threads == 0 || threads > 1024) throw Error("threads must be in [1, 1024], got " + std::to_string(threads));
  if (tile == 0) throw Error("tile size must be positive");
  if (spp == 0 || spp > 1u << 20) throw Error("samples per pixel must be in [1, 1048576], got " + std::to_string(spp));
}

TraversalStats render_rect(const RenderContext& ctx, const Integrator& integrator, const RenderSettings& s,
                           PixelRect rect, Vec3* linear, std::uint8_t* rgb, std::size_t stride) {
  if (rect.x1 > s.width || rect.y1 > s.height || rect.x0 >= rect.x1 || rect.y0 >= rect.y1)
    throw Error("render_rect: the rectangle is empty or outside the image");
  const PinholeCamera cam(ctx.camera, s.width, s.height);
  // Motion blur: the camera at each sample's time where it moves, and times
  // below 1 (the shutter's close belongs to the next frame's open).
  const bool motion = ctx.motion != nullptr;
  const bool camera_moves = motion && !(ctx.camera.eye == ctx.close_camera.eye && ctx.camera.look_at == ctx.close_camera.look_at &&
                                        ctx.camera.up == ctx.close_camera.up && ctx.camera.fov_y == ctx.close_camera.fov_y);
  // A bad close camera throws here, before any thread starts (a camera
  // between two good ones that is not, rare, throws from the sample's worker).
  if (camera_moves) (void)PinholeCamera(ctx.close_camera, s.width, s.height);
  constexpr float kLastTime = 0x1.fffffep-1f;
  const unsigned w = rect.x1 - rect.x0, h = rect.y1 - rect.y0;
  const unsigned tiles_x = (w + s.tile - 1) / s.tile, tiles_y = (h + s.tile - 1) / s.tile;
  // One cache line per worker: traversal counters are written on every node visit.
  struct alignas(64) WorkerStats { TraversalStats s; };
  std::vector<WorkerStats> per_worker(s.threads);
  parallel_for(static_cast<std::size_t>(tiles_x) * tiles_y, s.threads, [&](std::size_t tile, unsigned worker) {
    TraversalStats* stats = &per_worker[worker].s;
    const unsigned x0 = rect.x0 + static_cast<unsigned>(tile % tiles_x) * s.tile;
    const unsigned y0 = rect.y0 + static_cast<unsigned>(tile / tiles_x) * s.tile;
    const unsigned x1 = std::min(x0 + s.tile, rect.x1), y1 = std::min(y0 + s.tile, rect.y1);
    // The tile's 4x4 pixel blocks (from its corner) go to the integrator
    // together: one packet of camera rays each. The blocks' arrays are made
    // once a tile, and the pixels' streams seeded only where a sample draws
    // from them (jitter, or the integrator's own random numbers).
    constexpr unsigned kBlock = 4;
    const bool seeded = s.spp > 1 || integrator.uses_random();
    Rng rngs[kBlock * kBlock], times[kBlock * kBlock];
    float image_x[kBlock * kBlock], image_y[kBlock * kBlock];
    Ray rays[kBlock * kBlock];
    Vec3 sum[kBlock * kBlock], value[kBlock * kBlock];
    unsigned px[kBlock * kBlock], py[kBlock * kBlock];
    // On several threads a tile's pixels go to a buffer of the worker's own
    // first and then to the image a row at a time: side-by-side tiles on two
    // threads share the image's cache lines where they meet (48 bytes of RGB
    // per tile row), and writing them pixel by pixel cost 1.04-1.13x of a
    // two-thread raycast render (hand, kitchen, the dragon). On one thread
    // the pixels go straight to the image (the copy cost 1.4% there).
    // Motion blur: the tile's own copy of the context, whose time each
    // sample sets (a copy per sample was a tenth of a blurred raycast frame).
    std::optional<RenderContext> timed;
    if (motion) timed.emplace(ctx);
    const unsigned tw = x1 - x0;
    const bool buffered = s.threads > 1;
    thread_local std::vector<Vec3> tile_linear;
    thread_local std::vector<std::uint8_t> tile_rgb;
    Vec3* out_linear = linear + static_cast<std::size_t>(y0 - rect.y0) * stride + (x0 - rect.x0);
    std::uint8_t* out_rgb = rgb ? rgb + 3 * (static_cast<std::size_t>(y0 - rect.y0) * stride + (x0 - rect.x0)) : nullptr;
    std::size_t out_stride = stride;
    if (buffered) {
      tile_linear.resize(static_cast<std::size_t>(tw) * (y1 - y0));
      out_linear = tile_linear.data();
      if (rgb) {
        tile_rgb.resize(3 * tile_linear.size());
        out_rgb = tile_rgb.data();
      }
      out_stride = tw;
    }
    for (unsigned by = y0; by < y1; by += kBlock)
      for (unsigned bx = x0; bx < x1; bx += kBlock) {
        unsigned n = 0;
        for (unsigned y = by; y < std::min(by + kBlock, y1); ++y)
          for (unsigned x = bx; x < std::min(bx + kBlock, x1); ++x, ++n) {
            px[n] = x;
            py[n] = y;
            sum[n] = Vec3{};
            if (seeded) rngs[n] = pixel_rng(s.seed, static_cast<std::uint64_t>(y) * s.width + x);
          }
        if (motion)
          for (unsigned i = 0; i < n; ++i) times[i] = pixel_time_rng(s.seed, static_cast<std::uint64_t>(py[i]) * s.width + px[i]);
        for (unsigned k = 0; k < s.spp; ++k) {
          for (unsigned i = 0; i < n; ++i) {
            const float jx = s.spp == 1 ? 0.5f : rngs[i].uniform(), jy = s.spp == 1 ? 0.5f : rngs[i].uniform();
            image_x[i] = static_cast<float>(px[i]) + jx;
            image_y[i] = static_cast<float>(py[i]) + jy;
            rays[i] = cam.ray(image_x[i], image_y[i]);
          }
          if (!motion) {
            integrator.radiance_batch(ctx, std::span<const Ray>(rays, n), std::span<Rng>(rngs, n), std::span<Vec3>(value, n), stats);
          } else {
            // Each camera ray at its own time, through radiance() on the
            // tile's copy of the context, which carries it (a batch's rays
            // would need one each).
            for (unsigned i = 0; i < n; ++i) {
              RenderContext& at = *timed;
              at.time = std::min((static_cast<float>(k) + times[i].uniform()) / static_cast<float>(s.spp), kLastTime);
              const Ray ray = camera_moves ? PinholeCamera(lerp_camera(ctx.camera, ctx.close_camera, at.time), s.width, s.height)
                                                 .ray(image_x[i], image_y[i])
                                           : rays[i];
              value[i] = integrator.radiance(at, ray, rngs[i], stats);
            }
          }
          for (unsigned i = 0; i < n; ++i) sum[i] += value[i];
        }
        for (unsigned i = 0; i < n; ++i) {
          const Vec3 c = sum[i] / static_cast<float>(s.spp);
          const std::size_t at = static_cast<std::size_t>(py[i] - y0) * out_stride + (px[i] - x0);
          out_linear[at] = c;
          if (out_rgb) encode_pixel(c, s.tonemap, out_rgb + 3 * at);
        }
      }
    if (buffered)
      for (unsigned y = y0; y < y1; ++y) {
        const std::size_t from = static_cast<std::size_t>(y - y0) * tw;
        const std::size_t at = static_cast<std::size_t>(y - rect.y0) * stride + (x0 - rect.x0);
        std::copy_n(tile_linear.data() + from, tw, linear + at);
        if (rgb) std::copy_n(tile_rgb.data() + 3 * from, 3 * static_cast<std::size_t>(tw), rgb + 3 * at);
      }
  });
  TraversalStats total;
  for (const auto& pw : per_worker) total += pw.s;
  return total;
}

RenderResult render(const RenderContext& ctx, const Integrator& integrator, const RenderSettings& s, bool rgb) {
  s.validate();
  const std::uint64_t pixels = static_cast<std::uint64_t>(s.width) * s.height;
  // 3 bytes of PNG colour and 12 of linear radiance per pixel, and the PNG encoder's copy.
  require_memory(pixels * (3 + 12 + 4),
                 "a " + std::to_string(s.width) + "x" + std::to_string(s.height) + " image", "-res");
  RenderResult result;
  if (rgb) result.image = Image(s.width, s.height);
  result.linear.resize(static_cast<std::size_t>(s.width) * s.height);
  const Timer timer;
  result.stats = render_rect(ctx, integrator, s, PixelRect{0, 0, s.width, s.height}, result.linear.data(),
                             rgb ? result.image.rgb.data() : nullptr, s.width);
  result.ms = timer.ms();
  return result;
}

}  // namespace atracer
