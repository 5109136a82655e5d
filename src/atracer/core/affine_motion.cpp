#include "atracer/core/affine_motion.h"

#include <algorithm>
#include <cmath>

#include "atracer/core/motion.h"
#include "atracer/util/error.h"

namespace atracer {

namespace {
struct D3 {
  double x, y, z;
};
double dot3(const D3& a, const D3& b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
D3 sub_scaled(const D3& a, double s, const D3& b) { return {a.x - s * b.x, a.y - s * b.y, a.z - s * b.z}; }
D3 scaled(const D3& a, double s) { return {a.x * s, a.y * s, a.z * s}; }
D3 cross3(const D3& a, const D3& b) { return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; }

/// The rotation matrix of unit quaternion q, in double (rows).
void rotation_matrix(const Quat& q, double r[3][3]) {
  const double x = q[0], y = q[1], z = q[2], w = q[3];
  const double n = x * x + y * y + z * z + w * w, s = n > 0 ? 2 / n : 0;
  r[0][0] = 1 - s * (y * y + z * z); r[0][1] = s * (x * y - w * z);     r[0][2] = s * (x * z + w * y);
  r[1][0] = s * (x * y + w * z);     r[1][1] = 1 - s * (x * x + z * z); r[1][2] = s * (y * z - w * x);
  r[2][0] = s * (x * z - w * y);     r[2][1] = s * (y * z + w * x);     r[2][2] = 1 - s * (x * x + y * y);
}

/// S x for S's upper triangle (DecomposedAffine::scale).
Vec3 upper(const float s[6], const Vec3& x) { return {s[0] * x.x + s[1] * x.y + s[2] * x.z, s[3] * x.y + s[4] * x.z, s[5] * x.z}; }

/// What at() lerps and slerps, at `time`.
DecomposedAffine between(const DecomposedAffine& a, const DecomposedAffine& b, float time) {
  DecomposedAffine d;
  for (int k = 0; k < 6; ++k) d.scale[k] = a.scale[k] + (b.scale[k] - a.scale[k]) * time;
  d.rotation = slerp(a.rotation, b.rotation, time);
  d.translation = lerp_point(a.translation, b.translation, time);
  return d;
}
}  // namespace

DecomposedAffine decompose(const Affine& a) {
  if (!a.finite()) throw Error("a transform to decompose is not finite");
  const D3 c0{a.m[0][0], a.m[1][0], a.m[2][0]}, c1{a.m[0][1], a.m[1][1], a.m[2][1]}, c2{a.m[0][2], a.m[1][2], a.m[2][2]};
  const double u00 = std::sqrt(dot3(c0, c0));
  if (!(u00 > 0)) throw Error("a transform to decompose is not invertible");
  const D3 q0 = scaled(c0, 1 / u00);
  const double u01 = dot3(q0, c1);
  const D3 v1 = sub_scaled(c1, u01, q0);
  const double u11 = std::sqrt(dot3(v1, v1));
  if (!(u11 > 0)) throw Error("a transform to decompose is not invertible");
  const D3 q1 = scaled(v1, 1 / u11);
  const double u02 = dot3(q0, c2);
  D3 v2 = sub_scaled(c2, u02, q0);
  const double u12 = dot3(q1, v2);
  v2 = sub_scaled(v2, u12, q1);
  double u22 = std::sqrt(dot3(v2, v2));
  if (!(u22 > 0)) throw Error("a transform to decompose is not invertible");
  D3 q2 = scaled(v2, 1 / u22);
  if (dot3(cross3(q0, q1), q2) < 0) {  // a mirror: Q a proper rotation, S's last diagonal entry negative
    q2 = scaled(q2, -1);
    u22 = -u22;
  }
  // Q's rows i, columns j: Q[i][j] = q_j[i]; its quaternion by Shepperd's method.
  const double m[3][3] = {{q0.x, q1.x, q2.x}, {q0.y, q1.y, q2.y}, {q0.z, q1.z, q2.z}};
  const double tr = m[0][0] + m[1][1] + m[2][2];
  double w, x, y, z;
  if (tr > 0) {
    const double s = 2 * std::sqrt(tr + 1);
    w = s / 4, x = (m[2][1] - m[1][2]) / s, y = (m[0][2] - m[2][0]) / s, z = (m[1][0] - m[0][1]) / s;
  } else if (m[0][0] >= m[1][1] && m[0][0] >= m[2][2]) {
    const double s = 2 * std::sqrt(1 + m[0][0] - m[1][1] - m[2][2]);
    w = (m[2][1] - m[1][2]) / s, x = s / 4, y = (m[0][1] + m[1][0]) / s, z = (m[0][2] + m[2][0]) / s;
  } else if (m[1][1] >= m[2][2]) {
    const double s = 2 * std::sqrt(1 + m[1][1] - m[0][0] - m[2][2]);
    w = (m[0][2] - m[2][0]) / s, x = (m[0][1] + m[1][0]) / s, y = s / 4, z = (m[1][2] + m[2][1]) / s;
  } else {
    const double s = 2 * std::sqrt(1 + m[2][2] - m[0][0] - m[1][1]);
    w = (m[1][0] - m[0][1]) / s, x = (m[0][2] + m[2][0]) / s, y = (m[1][2] + m[2][1]) / s, z = s / 4;
  }
  DecomposedAffine d;
  const double s[6] = {u00, u01, u02, u11, u12, u22};
  for (int k = 0; k < 6; ++k) d.scale[k] = static_cast<float>(s[k]);
  d.rotation = normalized({static_cast<float>(x), static_cast<float>(y), static_cast<float>(z), static_cast<float>(w)});
  d.translation = {a.m[0][3], a.m[1][3], a.m[2][3]};
  return d;
}

Affine compose(const DecomposedAffine& d) {
  const Quat& q = d.rotation;
  const Affine r = Affine::from_quaternion(q[3], q[0], q[1], q[2]);
  const float* s = d.scale;
  const float su[3][3] = {{s[0], s[1], s[2]}, {0, s[3], s[4]}, {0, 0, s[5]}};
  Affine out;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) out.m[i][j] = r.m[i][0] * su[0][j] + r.m[i][1] * su[1][j] + r.m[i][2] * su[2][j];
  }
  out.m[0][3] = d.translation.x;
  out.m[1][3] = d.translation.y;
  out.m[2][3] = d.translation.z;
  return out;
}

AffineMotion::AffineMotion(const Affine& open, const Affine& close, Vec3 pivot) : open_(open), close_(close), pivot_(pivot) {
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 4; ++j) moves_ = moves_ || open.m[i][j] != close.m[i][j];
  if (!moves_) return;
  a_ = decompose(open);
  b_ = decompose(close);
  a_.translation = open.point(pivot);
  b_.translation = close.point(pivot);
  if (dot(a_.rotation, b_.rotation) < 0)
    for (float& c : b_.rotation) c = -c;
}

Affine AffineMotion::at(float time) const {
  if (!moves_ || time <= 0) return open_;
  if (time >= 1) return close_;
  Affine m = compose(between(a_, b_, time));  // x -> T + L x; T - L pivot makes it turn about the pivot
  const Vec3 lp = m.vector(pivot_);
  m.m[0][3] -= lp.x;
  m.m[1][3] -= lp.y;
  m.m[2][3] -= lp.z;
  return m;
}

BBox AffineMotion::sweep(const BBox& object) const {
  BBox out = open_.box(object);
  if (!moves_ || object.empty()) return out;
  out.extend(close_.box(object));
  const double whole = 2 * std::acos(std::min(1.0, static_cast<double>(std::fabs(dot(a_.rotation, b_.rotation)))));
  const int pieces = std::clamp(static_cast<int>(std::ceil(whole / 0.05)), 1, 64);
  for (int i = 0; i < pieces; ++i) {
    const float ta = static_cast<float>(i) / static_cast<float>(pieces), tb = static_cast<float>(i + 1) / static_cast<float>(pieces);
    const DecomposedAffine da = between(a_, b_, ta), db = between(a_, b_, tb), dm = between(a_, b_, 0.5f * (ta + tb));
    double r[3][3];
    rotation_matrix(dm.rotation, r);
    // R(t) turns away from the piece's middle R(m) by at most as far as R(a)
    // or R(b) do (slerp and normalised lerp move monotonically along the
    // arc): 2 sin(angle / 2) = 2 sqrt(1 - cos^2(angle / 2)).
    const Quat qm = normalized(dm.rotation);
    const double c = std::min({1.0, std::fabs(static_cast<double>(dot(qm, normalized(da.rotation)))),
                               std::fabs(static_cast<double>(dot(qm, normalized(db.rotation))))});
    const double turn = 2 * std::sqrt(std::max(0.0, 1 - c * c)) * (1 + 1e-6) + 1e-7;
    double reach = 0;
    BBox piece;
    for (int k = 0; k < 8; ++k) {
      const Vec3 x = Vec3{(k & 1) ? object.hi.x : object.lo.x, (k & 2) ? object.hi.y : object.lo.y, (k & 4) ? object.hi.z : object.lo.z} - pivot_;
      for (const auto& [y, t] : {std::pair{upper(da.scale, x), da.translation}, std::pair{upper(db.scale, x), db.translation}}) {
        const double yd[3] = {y.x, y.y, y.z};
        reach = std::max(reach, std::sqrt(yd[0] * yd[0] + yd[1] * yd[1] + yd[2] * yd[2]));
        Vec3 p;
        for (int row = 0; row < 3; ++row)
          p[row] = static_cast<float>(t[row] + r[row][0] * yd[0] + r[row][1] * yd[1] + r[row][2] * yd[2]);
        piece.extend(p);
      }
    }
    // And 2^-18 of |S x| and of |S pivot| (at() subtracts L pivot) for at()'s float roundings.
    const double lever = std::max(length(upper(da.scale, pivot_)), length(upper(db.scale, pivot_)));
    const auto g = static_cast<float>((turn + 0x1p-18) * reach + 0x1p-18 * lever);
    piece.lo = piece.lo - Vec3{g, g, g};
    piece.hi = piece.hi + Vec3{g, g, g};
    out.extend(piece);
  }
  return out;
}

}  // namespace atracer
