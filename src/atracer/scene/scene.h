#pragma once
/// \file Scenes: fixed-topology triangle meshes with one vertex-position array
/// per animation frame, materials, a camera and a point light. Loaders and
/// generators produce a Scene; nothing downstream knows where it came from.
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "atracer/core/triangle.h"
#include "atracer/scene/texture.h"

namespace atracer {

/// Surface description (Wavefront MTL vocabulary; the renderer uses what it needs).
struct Material {
  std::string name = "default";
  Vec3 diffuse{0.8f, 0.8f, 0.8f};   ///< Kd, linear RGB in [0, 1].
  Vec3 specular{0.0f, 0.0f, 0.0f};  ///< Ks.
  float shininess = 0.0f;           ///< Ns.
  float ior = 1.0f;                 ///< Ni.
  float opacity = 1.0f;             ///< d (1 = opaque).
  int illum = 1;                    ///< MTL illumination model.
  std::shared_ptr<const Texture> diffuse_map;  ///< map_Kd, or null.
  Vec3 emission{0.0f, 0.0f, 0.0f};  ///< Emitted radiance (path tracer), linear RGB.
};

/// A parallelogram light corner + a u + b v (a, b in [0, 1]) emitting radiance
/// on both sides. Sampled by next-event estimation; not itself visible.
struct AreaLight {
  Vec3 corner, u, v;
  Vec3 radiance{1.0f, 1.0f, 1.0f};
};

/// Pinhole camera. fov_y is the full vertical field of view in degrees.
struct Camera {
  Vec3 eye{0.0f, 0.0f, 5.0f};
  Vec3 look_at{0.0f, 0.0f, 0.0f};
  Vec3 up{0.0f, 1.0f, 0.0f};
  float fov_y = 45.0f;
};

/// Point light; radiance falls off with 1/d^2 only when `falloff` is set.
struct PointLight {
  Vec3 position{0.0f, 10.0f, 10.0f};
  Vec3 color{1.0f, 1.0f, 1.0f};
  float intensity = 1.0f;
  bool falloff = false;
};

/// Where vertex positions for each frame come from: stored arrays (OBJ
/// sequences) or an on-demand evaluation (procedural and keyframed scenes),
/// so an 800-frame animation need not sit in memory.
class FrameSource {
 public:
  virtual ~FrameSource() = default;
  virtual std::size_t frame_count() const = 0;
  /// Writes the vertex positions of `frame` (< frame_count()) into out.
  virtual void positions(std::size_t frame, std::vector<Vec3>& out) const = 0;
  /// How many normals each frame has (Scene::normal_indices point into them); 0: none.
  virtual std::size_t normal_count() const { return 0; }
  /// Writes the normals of `frame` (normal_count() of them, any length) into out.
  virtual void normals(std::size_t frame, std::vector<Vec3>& out) const { (void)frame; out.clear(); }
};

/// Frames held in memory, one position array each, and optionally normals:
/// one array for every frame, or one per frame.
class StoredFrames final : public FrameSource {
 public:
  explicit StoredFrames(std::vector<std::vector<Vec3>> frames, std::vector<std::vector<Vec3>> normals = {})
      : frames_(std::move(frames)), normals_(std::move(normals)) {}
  /// One frame, its arrays moved in. (A braced list of vectors would copy
  /// them: an initializer_list's elements are const; 38 MB at 6.4M triangles.)
  static std::shared_ptr<StoredFrames> one(std::vector<Vec3> positions, std::vector<Vec3> normals = {}) {
    std::vector<std::vector<Vec3>> frames(1), normal_frames;
    frames[0] = std::move(positions);
    if (!normals.empty()) normal_frames.push_back(std::move(normals));
    return std::make_shared<StoredFrames>(std::move(frames), std::move(normal_frames));
  }
  std::size_t frame_count() const override { return frames_.size(); }
  void positions(std::size_t frame, std::vector<Vec3>& out) const override { out = frames_.at(frame); }
  std::size_t normal_count() const override { return normals_.empty() ? 0 : normals_.front().size(); }
  void normals(std::size_t frame, std::vector<Vec3>& out) const override {
    if (normals_.empty()) out.clear();
    else out = normals_.size() == 1 ? normals_.front() : normals_.at(frame);
  }

 private:
  std::vector<std::vector<Vec3>> frames_;
  std::vector<std::vector<Vec3>> normals_;
};

/// What a structure sees of one frame: positions and the triangle index list
/// (and, for shading only, the frame's normals).
class InstancedFrame;

struct SceneView {
  std::span<const Vec3> positions;
  std::span<const std::uint32_t> indices;  ///< 3 per triangle.
  std::span<const Vec3> normals{};                ///< Unit shading normals of this frame, or empty.
  std::span<const std::uint32_t> normal_indices{};  ///< Empty, or 3 per triangle into normals (kInvalidId: facet normal).
  /// The scene's frame these positions are of (FrameData::view), or
  /// kNoFrame; what a two-level structure (InstancedAccel) places its
  /// instances by.
  std::size_t frame = kNoFrame;
  /// With `frame`: the scene time frame + fraction these positions are of,
  /// fraction in [0, 1) (a TimedFrame between two frames, motion blur).
  float fraction = 0;
  static constexpr std::size_t kNoFrame = ~std::size_t{0};
  /// For shading: this frame's material ids and texture coordinates (the
  /// scene's, or its frame's where the topology changes; FrameData::view
  /// fills them). Empty material_ids: the renderer reads the scene's.
  std::span<const std::uint32_t> material_ids{};
  std::span<const std::uint32_t> texcoord_indices{};
  std::span<const Vec2> texcoords{};
  /// Where the scene stores no soup (Instancing::soupless): its frame's
  /// instances and meshes, which shading resolves a hit's triangle through
  /// (positions and indices are then empty); else null.
  const InstancedFrame* instanced = nullptr;

  /// The soup's triangles (none where `instanced`: see world_triangle_count).
  std::size_t triangle_count() const { return indices.size() / 3; }
  /// The triangles traced: the soup's, or the instances'.
  std::size_t world_triangle_count() const;
  Triangle triangle(std::size_t i) const {
    return {positions[indices[3 * i]], positions[indices[3 * i + 1]], positions[indices[3 * i + 2]]};
  }
  /// The frame's box (the instances' where `instanced`).
  BBox bounds() const;
};

/// Frames [first, first + count) of another source (--frames).
class SubrangeFrames final : public FrameSource {
 public:
  SubrangeFrames(std::shared_ptr<const FrameSource> base, std::size_t first, std::size_t count)
      : base_(std::move(base)), first_(first), count_(count) {}
  std::size_t frame_count() const override { return count_; }
  void positions(std::size_t frame, std::vector<Vec3>& out) const override { base_->positions(first_ + frame, out); }
  std::size_t normal_count() const override { return base_->normal_count(); }
  void normals(std::size_t frame, std::vector<Vec3>& out) const override { base_->normals(first_ + frame, out); }

 private:
  std::shared_ptr<const FrameSource> base_;
  std::size_t first_, count_;
};

struct Instancing;

/// One frame's own triangles, where a scene's topology changes from frame to
/// frame (Scene::topologies; an OBJ sequence whose frames have other
/// vertices or faces): what the Scene's fields of the same names hold for
/// the whole animation otherwise.
struct FrameTopology {
  std::size_t vertex_count = 0;
  std::vector<std::uint32_t> indices, material_ids;
  std::vector<Vec2> texcoords;
  std::vector<std::uint32_t> texcoord_indices, normal_indices;
  std::size_t normal_count = 0;  ///< The frame's normals (FrameSource::normals), which normal_indices point into.
  std::size_t triangle_count() const { return indices.size() / 3; }
};

/// An animated triangle scene: fixed topology, or one per frame (topologies).
struct Scene {
  std::string name;
  std::size_t vertex_count = 0;
  std::vector<std::uint32_t> indices;        ///< 3 per triangle, into the frame's positions.
  std::vector<std::uint32_t> material_ids;   ///< One per triangle, into materials.
  std::vector<Vec2> texcoords;               ///< Optional.
  std::vector<std::uint32_t> texcoord_indices;  ///< Empty, or 3 per triangle into texcoords.
  /// Empty, or 3 per triangle into the frame's normals (FrameSource::normals);
  /// kInvalidId where a triangle has none (it shades with its facet normal).
  std::vector<std::uint32_t> normal_indices;
  /// Where the scene has no normals: smooth-shade with normals recomputed from
  /// each frame's positions (area-weighted over the triangles sharing a vertex;
  /// catalog key "smooth", flag --smooth). Ignored where it has normals.
  bool smooth = false;
  std::vector<Material> materials;           ///< Never empty once validated (index 0 is the default).
  std::shared_ptr<const FrameSource> frames;
  Camera camera;
  std::vector<Camera> frame_cameras;         ///< Optional: one camera per frame (animated camera).
  PointLight light;
  std::vector<AreaLight> area_lights;        ///< Soft-shadow lights (path tracer).
  Vec3 sky{0.0f, 0.0f, 0.0f};                ///< Radiance of rays that leave the scene (path tracer, AO sees it as open).
  bool has_camera = false;                   ///< False: frame the camera automatically.
  bool camera_given = true;                  ///< False: the camera was framed automatically (checked when rendering).
  bool has_light = false;
  std::vector<std::string> warnings;         ///< Non-fatal problems found while loading.
  std::vector<std::string> about;            ///< What the file holds, a line each, for `atracer info` (glTF: its nodes, meshes, skins, animations).
  /// Where the loader knows the scene's objects (scene/instancing.h): the
  /// meshes and instances these triangles are, for a two-level structure;
  /// null for a soup, and after --flatten.
  std::shared_ptr<const Instancing> instancing;
  /// Empty: every frame has the triangles above. Else one per frame (frames
  /// with the same triangles share one; frame 0's are also the fields
  /// above): the frame's own vertex count, triangles, materials and
  /// coordinates, which FrameData::load takes, and a change of which
  /// rebuilds the structure (rebuild reason "topology").
  std::vector<std::shared_ptr<const FrameTopology>> topologies;
  const FrameTopology* topology_at(std::size_t frame) const { return topologies.empty() ? nullptr : topologies.at(frame).get(); }
  /// After topologies changed (a frame range): the fields above become the
  /// first frame's triangles, and topologies empty where every frame shares them.
  void take_topology_of_first_frame();
  /// No file normals anywhere (--flat, a procedural animation): normal_indices
  /// cleared, in every frame's topology too.
  void drop_normals();

  /// The soup's triangles (none where the scene is its instances alone).
  std::size_t triangle_count() const { return indices.size() / 3; }
  /// The triangles traced: the soup's, or the instances' where it stores
  /// none (Instancing::soupless).
  std::size_t world_triangle_count() const;
  std::size_t frame_count() const { return frames ? frames->frame_count() : 0; }
  /// Frames at the end that are not rendered: --frames A:B with --shutter
  /// keeps frame B + 1, which B's shutter closes in (SceneRequest::keep_next_frame).
  std::size_t trailing_frames = 0;
  /// The frames a job renders: all but the trailing ones.
  std::size_t rendered_frame_count() const { return frame_count() - trailing_frames; }
  const Camera& camera_at(std::size_t frame) const {
    return frame < frame_cameras.size() ? frame_cameras[frame] : camera;
  }
  /// Checks indices, materials and texture coordinates; throws Error naming `name`.
  void validate() const;
  /// Makes every material renderable, with a warning for each change: colours
  /// clamped to finite values >= 0, opacity to [0, 1], an index of refraction
  /// that is not a positive finite number set to 1 (MTL exporters write Ni 0;
  /// negative ones made NaN pixels). Loaders call it before validate().
  void sanitize_materials();
  /// Each distinct warning once, in the order of first appearance, with
  /// " (N times)" where it came N > 1 times (a part file included by ten
  /// robots gave ten copies of each of its warnings). Loaders call it last.
  void collapse_warnings();
};

/// One frame's positions together with the view a structure builds from.
class FrameData {
 public:
  FrameData(const Scene& scene, std::size_t frame);
  /// Re-evaluates positions for another frame, reusing the buffer. Throws
  /// Error for a frame that does not exist or whose positions are bad, and
  /// leaves the frame empty then (no positions, no triangles).
  void load(const Scene& scene, std::size_t frame);
  SceneView view() const {
    SceneView v{positions_, *indices_, {}, {}, frame_};
    if (normal_indices_) { v.normals = normals_; v.normal_indices = *normal_indices_; }
    v.material_ids = *material_ids_;
    v.texcoord_indices = *texcoord_indices_;
    v.texcoords = *texcoords_;
    v.instanced = instanced_.get();
    return v;
  }
  /// Whether this frame carries shading normals (given, or recomputed for a smooth scene).
  bool has_normals() const { return normal_indices_ != nullptr; }
  std::size_t frame() const { return frame_; }

 private:
  std::vector<Vec3> positions_;
  std::vector<Vec3> normals_;
  const std::vector<std::uint32_t>* indices_ = nullptr;
  const std::vector<std::uint32_t>* normal_indices_ = nullptr;
  void load_checked(const Scene& scene, std::size_t frame);

  const std::vector<std::uint32_t>* material_ids_ = nullptr;
  const std::vector<std::uint32_t>* texcoord_indices_ = nullptr;
  const std::vector<Vec2>* texcoords_ = nullptr;
  std::size_t frame_ = 0;
  /// A soupless scene's frame (copies share it until one loads another frame).
  std::shared_ptr<InstancedFrame> instanced_;
};

/// An interpolated vertex normal made unit and turned into the hemisphere of
/// the unit facet normal `ng` (which faces the ray); ng itself where n is
/// (nearly) zero or not finite (opposite normals cancelled).
inline Vec3 shading_normal_towards(Vec3 n, Vec3 ng) {
  const float l = length(n);
  if (!(l > 1e-6f) || !std::isfinite(l)) return ng;
  return dot(n, ng) < 0 ? n / -l : n / l;
}

/// Unit vertex normals from positions: each vertex's is the sum of the
/// (area-weighted) normals of the triangles that use it, normalised; a vertex
/// of zero-area triangles only gets (0, 0, 0), and shading falls back to the facet.
void compute_vertex_normals(std::span<const Vec3> positions, std::span<const std::uint32_t> indices, std::vector<Vec3>& out);

/// A camera that looks at the box from the front (+z, slightly above), so the whole box fits.
Camera frame_box(const BBox& box, float fov_y = 45.0f);
/// Throws Error("WHERE: ...") unless the camera gives traceable rays: eye,
/// look-at and up finite and within kMaxRayCoordinate, the eye away from the look-at
/// point, up not parallel to the view direction, fov in (0, 180) degrees.
void validate_camera(const Camera& c, const std::string& where);
/// The range in which the float triangle tests answer correctly (README,
/// "Coordinate range"): every vertex coordinate within +-kMaxVertexCoordinate,
/// and a scene at least kMinSceneExtent across on its longest axis (or a single
/// point), for rays within ray_is_traceable's range. Beyond 1e10 a triangle's
/// products of three lengths (up to (3.5e10)^2 x 2e12 for a far ray origin)
/// approach float's 3.4e38 (vertices at 1e14 were missed by every structure);
/// below 1e-9 they sink into subnormals (a 1e-14 mesh gave t off by 2e-4, a
/// 1e-16 one no hit). FrameData::load checks every frame, Structure its mesh.
inline constexpr float kMaxVertexCoordinate = 1e10f;
inline constexpr float kMinSceneExtent = 1e-9f;
/// "" when positions lie in that range, else what is wrong ("vertex 9 lies
/// beyond +-1e10, ...", "vertex 3 is not finite", "the scene is only 2e-12
/// across ...").
std::string positions_out_of_range(std::span<const Vec3> positions);
/// A light above and to the right of the camera, outside the box.
PointLight light_for(const BBox& box, const Camera& camera);
/// Gives the scene a camera and light from frame 0's bounds where it has none.
void ensure_camera_and_light(Scene& scene);

}  // namespace atracer
