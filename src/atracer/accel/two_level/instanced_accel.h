#pragma once
/// \file A scene's two levels behind the Accel interface (issue 44), so that
/// the animation layer, the renderer, query and the statistics use them as
/// any structure: InstancedAccel keeps a TwoLevel over the scene's
/// Instancing and answers with the soup's triangle numbers
/// (Instancing::soup_of(first_triangle[instance] + the mesh's triangle)),
/// which is what shading reads. The views it is given say their frame (SceneView::frame); their
/// positions are not read (the meshes' own are).
///   - build(view): every mesh's structure built (a static mesh once for
///     the whole animation: later builds keep it), and the top level;
///   - refit(view): each deforming mesh refitted to the frame, the top level
///     rebuilt (rigid instances cost only that).
///   - build_motion(open, close) (--shutter, issue 47): the instances'
///     transforms at the two views' scene times (SceneView::frame +
///     fraction: between two frames, S and T lerped and R slerped, as
///     AffineMotion::at), each deforming mesh built for its positions at
///     both (lerped between frames) and traced at a ray's time, a static
///     mesh built once as without a shutter; refit_motion refits those.
///     intersect_at/occluded_at: TwoLevel's at that time. The soup's views
///     are what shading reads (their positions lerped, not slerped: the
///     normals of a turning instance are its chord's, within the square of
///     the angle it turns through in the shutter; its geometric normal is
///     triangle_at's, on the arc).
///   - a build or refit that throws leaves every mesh unbuilt and no top
///     level (forget): nothing to trace, nothing over freed positions.
/// sah_cost() is TwoLevel::sah_cost (the top tree's plus each instance's
/// mesh cost by its box's area); memory() counts both levels. Cannot be
/// saved.
#include <memory>
#include <string>
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/accel/motion_accel.h"
#include "atracer/accel/two_level/two_level.h"
#include "atracer/accel/two_level/two_level_accel.h"
#include "atracer/anim/shutter.h"
#include "atracer/core/affine_motion.h"
#include "atracer/scene/instancing.h"

namespace atracer {

class InstancedAccel final : public MotionAccel, public TwoLevelAccel {
 public:
  /// `bottom`: the meshes' structure (TwoLevel's names).
  InstancedAccel(std::shared_ptr<const Instancing> instancing, const std::string& bottom);
  std::string name() const override { return two_.bottom_kind(); }
  void build(const SceneView& scene, const BuildConfig& config) override;
  void refit(const SceneView& scene) override;
  bool intersect(Ray& ray, Hit& hit, TraversalStats* stats = nullptr) const override;
  bool occluded(const Ray& ray, TraversalStats* stats = nullptr) const override;
  /// Motion blur: `open` and `close` are the soup's views at the shutter's
  /// two ends (their frame and fraction say when).
  void build_motion(const SceneView& open, const SceneView& close, const BuildConfig& config) override;
  void refit_motion(const SceneView& open, const SceneView& close) override;
  bool intersect_at(Ray& ray, float time, Hit& hit, TraversalStats* stats = nullptr) const override;
  bool occluded_at(const Ray& ray, float time, TraversalStats* stats = nullptr) const override;
  /// Soup triangle prim at `time`: its instance's mesh triangle (lerped
  /// between the mesh's ends where it deforms) under the instance's
  /// transform at that time (AffineMotion::at). After build_motion only.
  bool triangle_at(std::uint32_t prim, float time, Triangle& out) const override;
  /// TwoLevel's batches (each instance's rays through its mesh's batch call).
  void intersect_batch(std::span<Ray> rays, std::span<Hit> hits, TraversalStats* stats = nullptr) const override;
  void occluded_batch(std::span<const Ray> rays, std::span<std::uint8_t> occluded, TraversalStats* stats = nullptr) const override;
  MemoryStats memory() const override { return two_.memory(); }
  std::size_t node_count() const override;
  std::string describe() const override;

  const TwoLevel& levels() const { return two_; }
  std::uint32_t instance_of(std::uint32_t triangle) const override;
  std::pair<std::size_t, std::size_t> take_mesh_counts() override {
    const std::pair<std::size_t, std::size_t> c{built_, refitted_};
    built_ = refitted_ = 0;
    return c;
  }

 private:
  std::size_t frame_of(const SceneView& view) const;
  /// The instances' transforms at scene time frame + fraction.
  void transforms_at(std::size_t frame, float fraction, std::vector<Affine>& out);
  /// The top level for `frame` from transforms_ (moving to next_ where
  /// `moving`), and the check of the soup `soup` against the instances at
  /// the open (at the close instead where `check_close`; neither where
  /// `check` is false).
  void place(const SceneView& soup, std::size_t frame, bool moving, bool check = true, bool check_close = false);
  /// After a failed build or refit: every mesh unbuilt, no top level.
  void forget() noexcept;
  /// fn(), and forget() where it throws (the build and refit calls' bodies).
  template <class Fn>
  void or_forget(Fn&& fn) {
    try {
      fn();
    } catch (...) {
      forget();
      throw;
    }
  }
  /// Every static mesh built (once while the settings stay the same).
  void build_static_meshes(const BuildConfig& config);
  /// Each deforming mesh at the shutter's two ends (mesh_open_, mesh_close_).
  void load_mesh_ends(const SceneView& open, const SceneView& close);
  /// The top level moving from the instances at `open` to those at `close`.
  void place_motion(const SceneView& open, const SceneView& close);

  std::shared_ptr<const Instancing> inst_;
  TwoLevel two_;
  BuildConfig config_;
  std::vector<FrameData> mesh_frames_;  ///< Each mesh's positions (as of the frame it was last built or refitted for).
  std::vector<Affine> transforms_, next_, following_;
  std::vector<InstanceView> placed_, placed_close_;
  std::vector<TimedFrame> mesh_open_, mesh_close_;  ///< Each deforming mesh at the shutter's ends (motion blur).
  std::size_t built_ = 0, refitted_ = 0;
  bool motion_ = false;  ///< Built for a shutter (build_motion).
  std::vector<AffineMotion> motions_;   ///< Each instance's from the open to the close (build_motion).
  std::vector<std::uint32_t> order_of_;  ///< Each soup triangle's number in the instances' order (where they differ).
  InstanceOwners owners_;
};

/// The structure a scene's frames are traced with: a two-level one where the
/// scene knows its instances (Scene::instancing; `embree*`: Embree's own two
/// levels, EmbreeInstancedAccel), else make_accel(name).
std::unique_ptr<Accel> make_scene_accel(const Scene& scene, const std::string& name);
/// The same from the scene's instances alone (null: a soup).
std::unique_ptr<Accel> make_scene_accel(std::shared_ptr<const Instancing> instancing, const std::string& name);

}  // namespace atracer
