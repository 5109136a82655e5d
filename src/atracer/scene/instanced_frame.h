#pragma once
/// \file One frame of a scene that stores no soup (Instancing::soupless: the
/// forest's billion triangles are only ever its instances' meshes): each
/// instance's transform of the frame, each mesh's positions and normals, and
/// what shading asks of the soup's triangle t, found through its instance
/// (Instancing::first_triangle: the soup of such a scene is the instances'
/// triangles in order, instance after instance). Its world triangles are
/// the ones flatten_instances() stores: each vertex to_world.point(v) of the
/// mesh's, each normal to_world.normal(n) made unit, so that shading a
/// two-level hit reads the same numbers as shading the flattened scene.
/// FrameData::load fills one for such a scene, and SceneView::instanced
/// points at it.
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include "atracer/core/affine.h"
#include "atracer/core/ray.h"
#include "atracer/scene/instancing.h"
#include "atracer/scene/scene.h"

namespace atracer {

class InstancedFrame {
 public:
  /// The frame's transforms and meshes (a static mesh is loaded once, and
  /// kept over later frames of the same scene). Throws Error naming the
  /// scene for a transform that is not finite or an instance whose world
  /// box leaves the coordinate range (kMaxVertexCoordinate).
  void load(const Scene& scene, std::size_t frame);

  struct Located {
    std::uint32_t instance, mesh, triangle;  ///< The instance, its mesh and the mesh's triangle.
  };
  /// Soup triangle t's instance and mesh triangle (t < triangle_count()).
  Located locate(std::uint32_t t) const;
  std::size_t triangle_count() const { return owners_.triangle_count(); }
  /// Soup triangle t in world space.
  Triangle triangle(std::uint32_t t) const;
  /// The shading normal at a hit of soup triangle hit.prim: the mesh's
  /// vertex normals interpolated, to the world and made unit, turned into
  /// ng's hemisphere (ng where the mesh has none), as shading_normal() does
  /// for a soup.
  Vec3 shading_normal(const Hit& hit, Vec3 ng) const;
  /// The material id of soup triangle t (into the scene's materials).
  std::uint32_t material(std::uint32_t t) const;
  /// Whether triangle hit.prim has texture coordinates, and where the hit
  /// lies in them: (0, 0) for a mesh without any where another mesh has
  /// them (as the flattened soup stores it), none where no mesh has them.
  bool texcoord(const Hit& hit, Vec2& uv) const;
  /// The world box of every instance (each mesh's box's corners transformed).
  const BBox& bounds() const { return bounds_; }
  const std::vector<Affine>& transforms() const { return to_world_; }
  /// Mesh m's view of this frame.
  SceneView mesh(std::size_t m) const { return meshes_.at(m).view(); }

 private:
  std::shared_ptr<const Instancing> inst_;  ///< Held, so that a reload of another scene cannot find its address reused.
  InstanceOwners owners_;
  std::vector<Affine> to_world_;
  std::vector<FrameData> meshes_;
  std::vector<BBox> mesh_boxes_;
  BBox bounds_;
  bool any_texcoords_ = false;  ///< Whether some mesh has texture coordinates.
  std::uint64_t serial_ = 0;    ///< Names its instances for locate()'s memory (never 0 once loaded).
};

/// The scene's instances as one soup (--flatten of a scene that stores
/// none): the instances' triangles in order, each mesh's positions and
/// normals through the instance's transform of every frame, evaluated on
/// demand. Throws Error naming the scene where the soup would not fit in
/// memory. A scene with a soup just forgets its instances.
void flatten_instances(Scene& scene);

}  // namespace atracer
