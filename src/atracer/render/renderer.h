#pragma once
/// \file Rendering: a pinhole camera, integrators (what a ray sees) and the
/// tiled, multithreaded loop that fills an image. Integrators see the scene
/// only through the Accel interface.
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/accel/motion_accel.h"
#include "atracer/render/image.h"
#include "atracer/scene/scene.h"
#include "atracer/util/rng.h"

namespace atracer {

/// Primary rays of a pinhole camera for a W x H image (pixel (0,0) top left).
class PinholeCamera {
 public:
  PinholeCamera(const Camera& camera, unsigned width, unsigned height);
  /// Ray through image position (x, y) in pixels; (x + 0.5, y + 0.5) is a pixel centre.
  Ray ray(float x, float y) const;

 private:
  Vec3 eye_, lower_left_, du_, dv_;
};

/// Everything an integrator may look at for one frame.
struct RenderContext {
  const Accel& accel;
  const Scene& scene;
  SceneView view;
  Camera camera;
  float epsilon = 1e-4f;  ///< Offset of secondary-ray origins, in scene units.
  float diagonal = 1.0f;  ///< Length of the frame's bounding-box diagonal (computed once).
  BBox box;               ///< The frame's box (with motion blur, both ends'): what epsilon and diagonal are of.
  /// The frame's material ids and texture coordinates: the view's
  /// (FrameData fills them; a scene's topology may change per frame), else the scene's.
  std::span<const std::uint32_t> material_ids, texcoord_indices;
  std::span<const Vec2> texcoords;
  /// Motion blur (set_motion): the structure's motion-blur form, the
  /// geometry and camera at the shutter's close (`view` and `camera` are its
  /// open), and the time in [0, 1) of the sample being traced, which
  /// render_rect sets on its own copy of the context for each camera ray:
  /// every ray that sample traces (shadow, AO, reflection, refraction,
  /// bounces) has the camera ray's time, and shading sees the hit triangle
  /// at that time. Null motion: rays have no time.
  const MotionAccel* motion = nullptr;
  SceneView close{};
  Camera close_camera;
  float time = 0;
  RenderContext(const Accel& a, const Scene& s, const SceneView& v, const Camera& c);
  /// Also sizes `epsilon` and `diagonal` by both ends' box (an explosion grows).
  void set_motion(const MotionAccel& m, const SceneView& close_view, const Camera& close_cam);
  /// What the integrators trace through: the structure, at `time` with motion blur.
  /// epsilon and diagonal from `box`.
  void size_by_box();
  bool intersect(Ray& ray, Hit& hit, TraversalStats* stats) const {
    return motion ? motion->intersect_at(ray, time, hit, stats) : accel.intersect(ray, hit, stats);
  }
  bool occluded(const Ray& ray, TraversalStats* stats) const {
    return motion ? motion->occluded_at(ray, time, stats) : accel.occluded(ray, stats);
  }
  void intersect_batch(std::span<Ray> rays, std::span<Hit> hits, TraversalStats* stats) const;
  void occluded_batch(std::span<const Ray> rays, std::span<std::uint8_t> occluded, TraversalStats* stats) const;
};

/// What one primary ray sees, in linear RGB.
class Integrator {
 public:
  virtual ~Integrator() = default;
  virtual std::string name() const = 0;
  /// `rng` is seeded from the pixel alone, so images do not depend on the thread that renders them.
  virtual Vec3 radiance(const RenderContext& ctx, Ray ray, Rng& rng, TraversalStats* stats) const = 0;
  /// radiance() of up to 16 camera rays of neighbouring pixels at once
  /// (rngs[i]: ray i's pixel stream), drawing each pixel's random numbers in
  /// the order radiance() would. The renderer hands it each tile's 4x4
  /// pixel blocks; an integrator overrides it to trace them through the
  /// structure's batch calls (ray packets). The default calls radiance().
  virtual void radiance_batch(const RenderContext& ctx, std::span<const Ray> rays, std::span<Rng> rngs,
                              std::span<Vec3> out, TraversalStats* stats) const;
  /// Whether radiance() draws from its rng. Where it does not (raycast,
  /// Whitted) and a pixel takes one sample, the renderer does not seed the
  /// pixels' streams (a fifth of a raycast frame's time outside the
  /// structure on the hand); the rngs it passes are then unseeded.
  virtual bool uses_random() const { return true; }
};

/// Up to 16 camera rays traced at once through the structure's
/// intersect_batch (what the integrators' batch forms start with).
struct CameraBatch {
  static constexpr std::size_t kMost = 16;
  Ray traced[kMost];  ///< The rays, each shortened to its hit.
  Hit hits[kMost];
  bool hit[kMost];
  std::size_t size = 0;
};
CameraBatch trace_camera_batch(const RenderContext& ctx, std::span<const Ray> rays, TraversalStats* stats);

/// The thesis's renderer: closest hit, one shadow ray to the point light, Lambert shading.
/// Its batch form traces the camera rays and then their shadow rays as packets.
class RaycastIntegrator final : public Integrator {
 public:
  std::string name() const override { return "raycast"; }
  bool uses_random() const override { return false; }
  Vec3 radiance(const RenderContext& ctx, Ray ray, Rng& rng, TraversalStats* stats) const override;
  void radiance_batch(const RenderContext& ctx, std::span<const Ray> rays, std::span<Rng> rngs, std::span<Vec3> out,
                      TraversalStats* stats) const override;
};

/// Settings of the integrators (render/integrators.h).
struct IntegratorSettings {
  unsigned max_depth = 5;      ///< Whitted: reflection/refraction depth; path: bounces.
  unsigned ao_samples = 16;    ///< AO rays per hit.
  float ao_distance = 0.0f;    ///< AO ray length; 0: a quarter of the scene's diagonal.
};

/// Makes an integrator by name (raycast, whitted, ao, path); throws Error for an unknown one.
std::unique_ptr<Integrator> make_integrator(const std::string& name, const IntegratorSettings& settings = {});
std::vector<std::string> integrator_names();

enum class ToneMap { Clamp, Reinhard };
/// The tone map a render mode's images are encoded with: Reinhard for the
/// path tracer (its radiance is unbounded), else a clamp. The CLI, the
/// viewer, the API and Python all take it from here.
inline ToneMap default_tonemap(std::string_view mode) { return mode == "path" ? ToneMap::Reinhard : ToneMap::Clamp; }

struct RenderSettings {
  unsigned width = 512, height = 512;
  unsigned threads = 1;
  unsigned tile = 16;   ///< Tile edge in pixels; tiles are the unit of scheduling.
  unsigned spp = 1;     ///< Samples per pixel: 1 shoots through the pixel centre, more jitter inside it.
  /// With motion blur (RenderContext::motion), sample k of a pixel's spp has
  /// the time (k + u) / spp, u uniform from a stream of the pixel's own
  /// (pixel_time_rng): stratified, and the same for any thread count, rank or block.
  std::uint64_t seed = 0;  ///< Mixed into every pixel's random stream (e.g. the frame number).
  ToneMap tonemap = ToneMap::Clamp;
  void validate() const;
};

struct RenderResult {
  Image image;
  std::vector<Vec3> linear;  ///< Linear radiance per pixel (row-major from the top), before tone mapping.
  TraversalStats stats;  ///< Summed over all threads (rays include shadow rays).
  double ms = 0;
};

/// Renders one image. The result is bit-identical for every thread count.
/// With `rgb` false the 8-bit image is left empty (result.image has no
/// pixels) and only the linear radiance is kept: for a caller that writes no
/// image, or encodes one (encode_image) only when it writes it.
RenderResult render(const RenderContext& ctx, const Integrator& integrator, const RenderSettings& settings,
                    bool rgb = true);

/// Pixels [x0, x1) x [y0, y1) of an image (x to the right, y down from the top).
struct PixelRect {
  unsigned x0 = 0, y0 = 0, x1 = 0, y1 = 0;
};

/// Renders the pixels of `rect` of the settings' image on settings.threads
/// threads: pixel (x, y) goes to linear[(y - y0) * stride + (x - x0)] and, when
/// `rgb` is given, its tone-mapped colour to rgb[3 * that]. Each pixel's value
/// is the one render() gives it, whichever rectangle it is rendered in: the
/// distributed renderer relies on this. Returns the summed traversal counters.
TraversalStats render_rect(const RenderContext& ctx, const Integrator& integrator, const RenderSettings& settings,
                           PixelRect rect, Vec3* linear, std::uint8_t* rgb, std::size_t stride);

/// The 8-bit sRGB colour render() writes for linear radiance `c`.
void encode_pixel(const Vec3& c, ToneMap tm, std::uint8_t* out);
/// The image render() writes for its linear radiance (width x height pixels).
Image encode_image(const std::vector<Vec3>& linear, unsigned width, unsigned height, ToneMap tm);
/// One channel of it: after the tone map, the byte encode_reference() gives
/// (found in a table of its 255 thresholds, so it costs no pow).
std::uint8_t encode(float linear, ToneMap tm);
/// The definition: lround(255 * clamp(linear, 0, 1)^(1/2.2)), NaN to 0.
std::uint8_t encode_reference(float linear);

/// The random stream of one pixel: depends on (seed, pixel) only.
Rng pixel_rng(std::uint64_t seed, std::uint64_t pixel);
/// The stream a pixel's sample times come from (motion blur): another than
/// pixel_rng's, so that blur changes no other random number.
Rng pixel_time_rng(std::uint64_t seed, std::uint64_t pixel);

/// Shading normal helpers shared by integrators.
Vec3 geometric_normal(const SceneView& view, std::uint32_t prim);
/// The normal to shade with at a hit, given the unit geometric normal `ng`
/// facing the ray: the frame's vertex normals interpolated with the hit's
/// barycentrics where the triangle has them (turned into ng's hemisphere),
/// else ng itself (flat shading).
Vec3 shading_normal(const SceneView& view, const Hit& hit, Vec3 ng);
/// The two at the context's time: with motion blur, of the hit triangle's
/// corners (and vertex normals) lerped from the shutter's open to its close;
/// the geometric normal of the triangle where the structure puts it
/// (MotionAccel::triangle_at: a turning instance's on its arc) where it says.
Vec3 geometric_normal(const RenderContext& ctx, std::uint32_t prim);
Vec3 shading_normal(const RenderContext& ctx, const Hit& hit, Vec3 ng);
/// What a ray that hits nothing sees: a sky brightening towards +y.
Vec3 background(const Ray& ray);
/// Diffuse albedo at a hit: the material colour, times its texture where it has one.
Vec3 albedo_at(const Scene& scene, const Hit& hit);
/// The same with the frame's material ids and texture coordinates (RenderContext's).
Vec3 albedo_at(const RenderContext& ctx, const Hit& hit);
/// The material of a hit's triangle (the frame's, or its instance's mesh's).
const Material& material_at(const RenderContext& ctx, const Hit& hit);

}  // namespace atracer
