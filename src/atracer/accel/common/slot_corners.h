#pragma once
/// \file SlotCorners: refit's cache of every leaf slot's three vertex indices.
/// A refit then walks the slots in order (the order the triangles are stored
/// in) and loads each triangle's vertices straight from the cache: the cache
/// is read in order and the vertex loads' addresses need no index load first,
/// so they can be prefetched ahead. (The alternatives both wait: a gather
/// through the ids waits on an index triple, then on three vertices; a
/// scatter in id order touches several cache lines of the copies per
/// triangle, all out of order.)
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <string>

#include "atracer/core/ray.h"
#include "atracer/core/triangle.h"
#include "atracer/scene/scene.h"
#include "atracer/util/aligned.h"
#include "atracer/util/error.h"

namespace atracer {

class SlotCorners {
 public:
  /// The slots changed (a build or a load): update() reads them again.
  void invalidate() { known_ = false; }

  /// Makes the cache current for `view` and `slots` slots whose ids
  /// id_of(s) (kInvalidId: padding, which keeps vertex 0) index the view's
  /// triangles. Reads the view's index array at the first call after
  /// invalidate() and whenever the view's index array is another one (address
  /// or size). Throws where a slot's id is not one of the view's triangles,
  /// or the view has too few positions for the cached indices (a refit needs
  /// the topology of the last build).
  /// `group` (`slots` must be a multiple of it) lays the cache out for SIMD: each group
  /// of slots keeps its first corners, then its second, then its third (see
  /// index()); 1 is three corners per slot in turn.
  template <class IdOf>
  void update(const SceneView& view, std::size_t slots, const IdOf& id_of, std::size_t group = 1) {
    if (!known_ || view.indices.data() != of_ || view.indices.size() != size_ || corners_.size() != slots * 3 ||
        group != group_) {
      known_ = false;
      group_ = group;
      corners_.assign(slots * 3, 0);
      vertices_used_ = 0;
      const std::size_t triangles = view.triangle_count();
      for (std::size_t s = 0; s < slots; ++s) {
        const std::uint32_t id = id_of(s);
        if (id == kInvalidId) continue;
        if (id >= triangles)
          throw Error("refit needs the topology of the last build: its leaves hold triangle " + std::to_string(id) +
                      ", the scene has " + std::to_string(triangles));
        for (std::size_t c = 0; c < 3; ++c) {
          const std::uint32_t v = view.indices[std::size_t{id} * 3 + c];
          corners_[index(s, c)] = v;
          vertices_used_ = std::max<std::size_t>(vertices_used_, std::size_t{v} + 1);
        }
      }
      known_ = true;
      of_ = view.indices.data();
      size_ = view.indices.size();
    }
    if (vertices_used_ > view.positions.size())
      throw Error("refit needs the topology of the last build: its triangles use vertex " + std::to_string(vertices_used_ - 1) +
                  ", the scene has " + std::to_string(view.positions.size()) + " vertices");
  }

  /// The cache: slot s's corner c (0-2) at index(s, c); with group 1, slot
  /// s's three at [3 s, 3 s + 3).
  const std::uint32_t* data() const { return corners_.data(); }
  std::size_t index(std::size_t s, std::size_t c) const { return ((s / group_) * 3 + c) * group_ + s % group_; }
  /// 1 + the greatest vertex index cached (0: none).
  std::size_t vertices_used() const { return vertices_used_; }
 private:
  AlignedVector<std::uint32_t> corners_;  ///< 3 per slot.
  const std::uint32_t* of_ = nullptr;     ///< The index array corners_ was read from, and its size.
  std::size_t size_ = 0;
  std::size_t vertices_used_ = 0;        ///< 1 + the greatest vertex index cached (0: none).
  std::size_t group_ = 1;               ///< update()'s group.
  bool known_ = false;  ///< Whether corners_ was read (whole) since the slots last changed.
};

}  // namespace atracer
