#pragma once
/// \file What the animation layer, the API and the statistics ask of any
/// structure over a scene's instances (Scene::instancing): atracer's own two
/// levels (InstancedAccel) and Embree's (EmbreeInstancedAccel). Both answer
/// with the soup's triangle numbers, which shading reads.
#include <cstdint>
#include <utility>

#include "atracer/accel/accel.h"

namespace atracer {

class TwoLevelAccel : public Accel {
 public:
  /// The instance of a soup triangle (for hits' instance ids).
  virtual std::uint32_t instance_of(std::uint32_t triangle) const = 0;
  /// Meshes built and refitted by the builds and refits since the last
  /// call (an update may build, then refit to its frame), which it zeroes.
  virtual std::pair<std::size_t, std::size_t> take_mesh_counts() = 0;
};

}  // namespace atracer
