#pragma once
/// \file A transform that moves through the shutter (motion blur of
/// instances, issue 47): decomposed as Embree's
/// rtcSetGeometryTransformQuaternion takes it, M = T R S, with S upper
/// triangular (scale and shear), R a rotation and T a translation; at a
/// time between its ends S and T are lerped and R slerped, so a spinning
/// instance turns on its arc instead of shrinking along the chord. Like
/// Embree's decomposition (its `shift`) it turns about a pivot: at time t,
/// x goes to T(t) + R(t) S(t) (x - pivot), T the pivot's world place, lerped.
/// The two levels take the mesh's box centre, so that an object spins about
/// itself while its centre moves on a straight line (about the object's
/// origin, a part far from it would swing along a chord).
#include "atracer/core/affine.h"
#include "atracer/core/bbox.h"
#include "atracer/core/quaternion.h"
#include "atracer/core/vec.h"

namespace atracer {

struct DecomposedAffine {
  /// S's upper triangle row by row: s00 s01 s02 s11 s12 s22 (a mirror makes s22 negative).
  float scale[6] = {1, 0, 0, 1, 0, 1};
  Quat rotation{0, 0, 0, 1};
  Vec3 translation{};
};

/// a's linear part as Q S (Gram-Schmidt in double: QR with a proper
/// rotation Q), its translation as T. `a` must be invertible (Error otherwise).
DecomposedAffine decompose(const Affine& a);
/// T R S as a matrix.
Affine compose(const DecomposedAffine& d);

/// An instance's transform moving from `open` (time 0) to `close` (time 1).
class AffineMotion {
 public:
  AffineMotion() = default;
  /// Both invertible (Error otherwise); `pivot` in object space.
  AffineMotion(const Affine& open, const Affine& close, Vec3 pivot = {});
  /// False where open and close are the same floats.
  bool moves() const { return moves_; }
  const Affine& open() const { return open_; }
  const Affine& close() const { return close_; }
  /// The transform at `time` in [0, 1]: `open` exactly at 0 and at every
  /// time where it does not move, `close` exactly at 1; between them
  /// S and the pivot's place lerped, R slerped (along the shorter arc).
  Affine at(float time) const;
  /// A box holding `object` under at(t) for every t in [0, 1]: the shutter
  /// cut into pieces over which the rotation turns by at most about 0.05
  /// radians (at most 64); over a piece [a, b] with middle m, at(t) x lies
  /// within the box of T(a) + R(m) S(a) y and T(b) + R(m) S(b) y, y = x - pivot (linear in
  /// t) grown by 2 sin(angle / 2) |S(t) x|, where angle (at most half the
  /// piece's turn) is how far R(t) may turn it away from R(m), and by
  /// 2^-18 of |S(t) y| and |S(t) pivot| for at()'s roundings in float.
  /// Not for the roundings in proportion to |T| (the pivot's world place)
  /// nor the rays' own: the caller pads for those, as world_box does (2^-20
  /// of the largest coordinate, some 16 times at()'s 2^-24 |T|).
  BBox sweep(const BBox& object) const;

 private:
  Affine open_, close_;
  DecomposedAffine a_, b_;  ///< Translations: the pivot's place; b_'s rotation on a_'s side (their dot product not negative).
  Vec3 pivot_;
  bool moves_ = false;
};

}  // namespace atracer
