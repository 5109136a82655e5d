#pragma once
/// \file What the animation layer, the API and the statistics ask of any
/// structure over a scene's instances (Scene::instancing), beside the
/// Accel it is: atracer's own two levels (InstancedAccel, a MotionAccel)
/// and Embree's (EmbreeInstancedAccel, an Accel). Both answer with the
/// soup's triangle numbers, which shading reads. Found from an Accel with
/// dynamic_cast<const TwoLevelAccel*>.
#include <cstdint>
#include <utility>

namespace atracer {

class TwoLevelAccel {
 public:
  virtual ~TwoLevelAccel() = default;
  /// The instance of a soup triangle (for hits' instance ids).
  virtual std::uint32_t instance_of(std::uint32_t triangle) const = 0;
  /// Meshes built and refitted by the builds and refits since the last
  /// call (an update may build, then refit to its frame), which it zeroes.
  virtual std::pair<std::size_t, std::size_t> take_mesh_counts() = 0;
};

}  // namespace atracer
