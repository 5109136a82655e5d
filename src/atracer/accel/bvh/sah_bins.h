#pragma once
/// \file The binned-SAH builder's bins (binned_sah.cpp's, internal): a
/// reference's bin, the bins of a node over the three axes, and the sweep
/// that finds the cheapest boundary. Wald 2007, with Embree's layout of a
/// reference (BuildRef) and its box-centre binning.
#include <algorithm>
#include <cstdint>
#include <utility>
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/accel/bvh/binned_sah.h"
#include "atracer/accel/common/binning.h"
#include "atracer/simd/simd.h"

namespace atracer::sah {

using f4 = simd::vfloat<4>;

/// The references are sorted themselves, not indices into them, so every
/// pass reads consecutive memory.
using Ref = BuildRef;

/// Where a reference bins: its box's centre, (lo + hi) / 2 with lo's fourth
/// lane (the index) left out, as BBox::center() computes it.
inline f4 centre(const Ref& r) {
  const f4 lo(__builtin_shufflevector(r.lo.v, r.hi.v, 0, 1, 2, 7));  // hi's fourth lane is 0
  return (lo + r.hi) * f4::broadcast(0.5f);
}

/// A box as two SIMD vectors (fourth lanes ignored); default empty. Extending
/// by a NaN coordinate leaves the box as it was, like BBox::extend.
struct Box4 {
  f4 lo = f4::broadcast(kInfinity), hi = f4::broadcast(-kInfinity);
  void extend(const f4& l, const f4& h) { lo = simd::min(l, lo); hi = simd::max(h, hi); }
  void extend(const f4& p) { extend(p, p); }
  void extend(const Box4& b) { extend(b.lo, b.hi); }
  /// Half the surface area of a non-empty box.
  float half_area() const {
    const f4 d = hi - lo;
    return d[0] * d[1] + d[1] * d[2] + d[2] * d[0];
  }
  BBox bbox() const { return {{lo[0], lo[1], lo[2]}, {hi[0], hi[1], hi[2]}}; }
};

/// Boxes of refs[begin, end) and of their centres (every builder over Refs
/// starts its nodes from these).
inline std::pair<Box4, Box4> range_bounds(const Ref* refs, std::uint32_t begin, std::uint32_t end) {
  Box4 b, c;
  for (std::uint32_t i = begin; i < end; ++i) {
    b.extend(refs[i].lo, refs[i].hi);
    c.extend(centre(refs[i]));
  }
  return {b, c};
}

/// Bins of one node over the three axes: box and count per axis and bin.
struct Bins {
  unsigned nb;
  std::vector<Box4> box;
  std::vector<std::uint32_t> count;
  explicit Bins(unsigned n) : nb(n), box(3 * static_cast<std::size_t>(n)), count(3 * static_cast<std::size_t>(n)) {}
  void clear() {
    std::fill(box.begin(), box.end(), Box4{});
    std::fill(count.begin(), count.end(), 0u);
  }
  /// Empties the bins and uses the first n (n <= the bins made) on each axis.
  void reset(unsigned n) {
    nb = n;
    std::fill(box.begin(), box.begin() + 3 * n, Box4{});
    std::fill(count.begin(), count.begin() + 3 * n, 0u);
  }
  void merge(const Bins& o) {
    for (std::size_t i = 0; i < box.size(); ++i) {
      box[i].extend(o.box[i]);
      count[i] += o.count[i];
    }
  }
};

/// Maps a centroid to its bin on each axis: (c - lo) * k, clamped to
/// [0, nb - 1] and truncated. A NaN goes to bin 0 (max(NaN, 0) is 0), a huge
/// k cannot overflow the conversion, and a flat axis (k = 0) is all bin 0.
struct Binner {
  f4 lo, k, last;
  Binner(const Box4& cbounds, unsigned nb) : lo(cbounds.lo) {
    const f4 extent = cbounds.hi - cbounds.lo;
    for (int a = 0; a < 4; ++a) k.set(a, a < 3 && extent[a] > 0 ? static_cast<float>(nb) / extent[a] : 0.0f);
    lo.set(3, 0.0f);
    last = f4::broadcast(static_cast<float>(nb - 1));
  }
  simd::vint<4> operator()(const f4& c) const {
    return simd::truncate(simd::min(simd::max((c - lo) * k, f4::broadcast(0.0f)), last));
  }
  void add(const Ref* refs, std::uint32_t begin, std::uint32_t end, Bins& bins) const {
    const unsigned nb = bins.nb;
    Box4* box = bins.box.data();
    std::uint32_t* count = bins.count.data();
    auto one = [&](const Ref& r, Box4* into, std::uint32_t* counts) {
      const simd::vint<4> b = (*this)(centre(r));
      for (unsigned a = 0; a < 3; ++a) {
        const unsigned j = a * nb + static_cast<unsigned>(b[static_cast<int>(a)]);
        into[j].extend(r.lo, r.hi);
        ++counts[j];
      }
    };
    std::uint32_t i = begin;
    if (nb <= kMaxSetBins && end - begin >= kTwoSets * nb) {
      // Neighbours mostly share their bins, and each update waits for the
      // one before it: every second reference goes to a second set of bins,
      // merged after (unions and sums: the same bins).
      Box4 box2[3 * kMaxSetBins];
      std::uint32_t count2[3 * kMaxSetBins] = {};
      for (; i + 1 < end; i += 2) {
        one(refs[i], box, count);
        one(refs[i + 1], box2, count2);
      }
      for (unsigned j = 0; j < 3 * nb; ++j) {
        box[j].extend(box2[j]);
        count[j] += count2[j];
      }
    }
    for (; i < end; ++i) one(refs[i], box, count);
  }
  /// add() takes a second set of bins from this many references a bin on,
  /// for nodes of at most kMaxSetBins bins.
  static constexpr unsigned kTwoSets = 8, kMaxSetBins = 64;
};

/// Which side of a split a reference goes to: bins [0, bin] of `axis` go
/// left. The same bin as Binner gives, decided on the one axis in scalars:
/// Binner's bin is at most `bin` (< nb - 1, a split's) exactly where
/// (c - lo) * k is not at least bin + 1 (a NaN, Binner's bin 0, goes left).
/// The centre's coordinate is read from the reference's memory, not taken
/// from a vector (which the compiler spilled to pick a lane).
struct SideTest {
  float lo, k, limit;
  int axis;
  SideTest(const Binner& b, int a, unsigned split_bin)
      : lo(b.lo[a]), k(b.k[a]), limit(static_cast<float>(split_bin + 1)), axis(a) {}
  bool operator()(const Ref& x) const {
    const float c = (x.lo[axis] + x.hi[axis]) * 0.5f;  // centre(x)[axis]: the same operations
    return !((c - lo) * k >= limit);
  }
};

struct Split {
  int axis = -1;
  unsigned bin = 0;  ///< References in bins [0, bin] go left.
  float cost = kInfinity;
  Box4 left, right;  ///< The children's boxes (from the bins).
};

/// The SAH's weight of `n` references: n, or the packs they fill (LeafRule).
inline float sah_count(std::uint32_t n, unsigned pack) {
  return static_cast<float>(pack ? (n + pack - 1) / pack : n);
}

/// The right sides of a sweep, per bin boundary: the half areas of the
/// bins right of it and their SAH weights (sah_count), one axis a lane.
struct SweepScratch {
  std::vector<f4> area, weight;
  explicit SweepScratch(unsigned nb) : area(nb), weight(nb) {}
};

/// The cheapest bin boundary over the three axes (axis -1: none, e.g. all
/// centroids equal), with the children's boxes. The three axes are swept at
/// once, one a SIMD lane; the costs, and so the choice, are those of a
/// sweep of each axis in turn (the first cheapest in axis, then bin order).
Split best_split(const BuildConfig& config, const Box4& bounds, const Box4& cbounds, const Bins& bins, SweepScratch& sweep,
                 unsigned pack);

}  // namespace atracer::sah
