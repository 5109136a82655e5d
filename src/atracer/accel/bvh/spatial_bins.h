#pragma once
/// \file The split BVH's spatial binning (spatial_sah.h), on the object
/// binning's SIMD boxes (sah_bins.h: lanes x, y, z; lane 3 is ignored, and
/// a reference's holds its id): a triangle's parts on either side of a
/// plane (split_parts, behind split_bounds) and a node's cheapest spatial
/// split over kSpatialBins bins per axis (best_spatial).
#include <span>

#include "atracer/accel/bvh/sah_bins.h"
#include "atracer/accel/bvh/spatial_sah.h"
#include "atracer/core/triangle.h"

namespace atracer::sah {

/// A point as lanes x, y, z, 0.
inline f4 lanes(const Vec3& v) { return f4(f4::native{v.x, v.y, v.z, 0.0f}); }

/// A triangle's corners, each as lanes x, y, z, 0.
struct Corners {
  f4 p[3];
  explicit Corners(const Triangle& t) : p{lanes(t.p0), lanes(t.p1), lanes(t.p2)} {}
};

/// Whether a box holds no point (on lanes 0-2).
/// One compare of the vectors (reading the lanes one by one and branching
/// on each was the spatial binning's hottest spot).
inline bool is_empty(const Box4& b) { return ((b.lo <= b.hi).bits() & 7u) != 7u; }

/// split_bounds on SIMD boxes: the parts of `t` within `box` on either side
/// of the plane at `pos` on `axis` (empty Box4s where there is none).
void split_parts(const Corners& t, const Box4& box, int axis, float pos, Box4& left, Box4& right);

/// The cheapest spatial split of a node on any axis: cut after bin `bin`
/// of kSpatialBins equal bins over the node's box on `axis`, at `plane`.
struct SpatialSplit {
  int axis = -1;  ///< -1: none.
  unsigned bin = 0;
  float cost = kInfinity;
  float plane = 0.0f;
};

/// Over the node's references `refs` (boxes of their triangles' parts in
/// it) within `bounds`: each one counted by the bins of its box's ends, and
/// one that spans several bins adding to each the box of its triangle's part
/// between the bin's planes, within its own box (Embree's spatial binning,
/// each plane's crossings computed once); the SAH (K_T, K_I, counts in
/// packs of `pack`) of every cut.
/// More than kBuildChunk references bin in chunks on `threads` threads,
/// merged: the same split for any thread count.
SpatialSplit best_spatial(std::span<const Triangle> tris, std::span<const Ref> refs, const Box4& bounds, const BuildConfig& config,
                          unsigned pack, unsigned threads = 1);

}  // namespace atracer::sah
