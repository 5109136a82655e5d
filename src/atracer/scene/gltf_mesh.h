#pragma once
/// \file One glTF 2.0 mesh read (issue 45): its triangle primitives (modes 4,
/// 5 and 6; points and lines counted and skipped) as one atracer mesh, with
/// the per-vertex data that deformation needs: morph targets' POSITION and
/// NORMAL deltas, and JOINTS_0/WEIGHTS_0 (and _1) for a skin.
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "atracer/scene/gltf_accessors.h"
#include "atracer/scene/gltf_deform.h"
#include "atracer/scene/scene.h"

namespace tinygltf {
class Model;
}

namespace atracer::gltf {

struct MeshData {
  /// Triangles, material ids (glTF material k as k + 1), texture coordinates
  /// and normal indices; no frames (the caller gives them: stored or deformed).
  Scene mesh;
  std::vector<Vec3> positions, normals;  ///< Every primitive's vertices in turn (normals empty: none).
  std::vector<MorphTarget> targets;      ///< Empty: no morph targets.
  unsigned influences = 0;               ///< Joints a vertex from JOINTS_n (0: none, 4 or 8).
  std::vector<std::uint32_t> joints;     ///< influences a vertex (0 where a primitive has none).
  std::vector<float> weights;            ///< influences a vertex, as read.
  std::string at;                        ///< "meshes[i]".
  /// The first vertex of each primitive read, and its index in the mesh.
  std::vector<std::size_t> primitive_first, primitive_index;
  /// The JSON path of the attribute `name` of vertex v's primitive.
  std::string attribute_at(std::size_t v, const std::string& name) const;
  /// The mesh with its vertices as its one stored frame (&&: moved out of this).
  Scene rigid() const&;
  Scene rigid() &&;
};

/// Reads meshes[index]; `materials` counts the scene's (the default first).
/// Throws Error naming the JSON path.
MeshData read_mesh(const tinygltf::Model& model, const Accessors& acc, std::size_t index, std::size_t materials, std::size_t& skipped_primitives);

/// skins[skin] bound to the mesh's joints and weights: its joint nodes,
/// inverse bind matrices (identity when absent) and each vertex's weights
/// normalised (every joint checked to lie in the skin, every weight finite
/// and not negative). Throws Error naming the JSON path.
std::shared_ptr<const SkinBinding> bind_skin(const tinygltf::Model& model, const Accessors& acc, std::size_t skin, const MeshData& mesh);

}  // namespace atracer::gltf
