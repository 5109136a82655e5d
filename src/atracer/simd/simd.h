#pragma once
/// \file Width-templated SIMD types: vfloat<N>, vint<N> and vmask<N> for
/// N = 4, 8, 16. They are built on the GCC/Clang vector extensions, which
/// the compiler lowers to SSE (4 lanes), AVX2 (8) or AVX-512 (16) when the
/// target has them and to plain scalar code on any other machine. The few
/// operations the extensions cannot express (movemask) use intrinsics here,
/// with a portable fallback; no intrinsics appear outside this file.
///
/// min/max follow x86 semantics exactly: min(a, b) = a < b ? a : b, so a NaN
/// in the first operand yields the second. Slab tests rely on this.
#include <cstdint>
#include <cstring>

#if defined(__SSE__) || defined(__AVX__) || defined(__AVX512F__)
#include <immintrin.h>
#endif

namespace atracer::simd {

/// Widest float vector the build target runs natively (informational).
#if defined(__AVX512F__)
inline constexpr int kNativeWidth = 16;
inline constexpr const char* kIsaName = "AVX-512";
#elif defined(__AVX2__)
inline constexpr int kNativeWidth = 8;
inline constexpr const char* kIsaName = "AVX2";
#elif defined(__SSE4_1__) || defined(__SSE2__)
inline constexpr int kNativeWidth = 4;
inline constexpr const char* kIsaName = "SSE";
#else
inline constexpr int kNativeWidth = 0;  // no SIMD unit: the vector types compile to scalar loops
inline constexpr const char* kIsaName = "scalar";
#endif

/// The lane count of the wide paths (brute force's packs, bvh8's ray
/// packets): 16 where a register holds 16 floats (AVX-512), else 8. With 16
/// lanes in two AVX2 registers per value those paths spilled (brute force
/// 6.1 against 1.1 ns a triangle test; bvh8 shadow packets up to 1.6x slower).
inline constexpr int kWideLanes = kNativeWidth >= 16 ? 16 : 8;

template <int N>
struct vmask;
template <int N>
struct vint;

/// The compiler's vector types per width (GCC ignores a template-dependent vector_size).
template <int N>
struct native_types;
template <>
struct native_types<4> {
  typedef float f __attribute__((vector_size(16)));
  typedef std::int32_t i __attribute__((vector_size(16)));
  typedef float f_unaligned __attribute__((vector_size(16), aligned(4), may_alias));
};
template <>
struct native_types<8> {
  typedef float f __attribute__((vector_size(32)));
  typedef std::int32_t i __attribute__((vector_size(32)));
  typedef float f_unaligned __attribute__((vector_size(32), aligned(4), may_alias));
};
template <>
struct native_types<16> {
  typedef float f __attribute__((vector_size(64)));
  typedef std::int32_t i __attribute__((vector_size(64)));
  typedef float f_unaligned __attribute__((vector_size(64), aligned(4), may_alias));
};

/// The 8-lane halves of a 16-lane vector and back: where the target has
/// 256-bit but no 512-bit registers (AVX2), a 16-lane operation the vector
/// extensions cannot express (movemask, minps, blendv) runs as two 8-lane
/// ones; GCC keeps a 16-lane vector in two registers, so the halves cost no
/// instruction. Without them movemask was a 16-step lane loop and min/max a
/// compare-and-blend: AVX2 packet shadow rays, see issue 11's note.
template <class V16>
inline auto lo_half(V16 x) { return __builtin_shufflevector(x, x, 0, 1, 2, 3, 4, 5, 6, 7); }
template <class V16>
inline auto hi_half(V16 x) { return __builtin_shufflevector(x, x, 8, 9, 10, 11, 12, 13, 14, 15); }

template <int N>
struct vfloat {
  static_assert(N == 4 || N == 8 || N == 16, "supported widths: 4, 8, 16");
  using native = typename native_types<N>::f;
  native v;

  vfloat() = default;
  explicit vfloat(native x) : v(x) {}
  /// All lanes x.
  static vfloat broadcast(float x) {
    // x - {0...} is x in every lane (-0 and NaN too) and compiles to one
    // broadcast; GCC 12 lowers a per-lane loop to a chain of lane inserts
    // (measured in the bvh8 traversal's profile).
    vfloat r;
    r.v = x - native{};
    return r;
  }
  /// An unaligned load through a may_alias vector type (as immintrin.h's
  /// _mm256_loadu_ps): GCC 12 turned the memcpy form into an integer-domain
  /// load that it then bounced through a stack slot under register pressure
  /// (bvh8's AVX2 slab test, two of its six bounds loads).
  static vfloat load(const float* p) {
    vfloat r;
    r.v = *reinterpret_cast<const typename native_types<N>::f_unaligned*>(p);
    return r;
  }
  void store(float* p) const { std::memcpy(p, &v, sizeof(native)); }
  float operator[](int i) const { return v[i]; }
  void set(int i, float x) { v[i] = x; }

  friend vfloat operator+(vfloat a, vfloat b) { return vfloat(a.v + b.v); }
  friend vfloat operator-(vfloat a, vfloat b) { return vfloat(a.v - b.v); }
  friend vfloat operator*(vfloat a, vfloat b) { return vfloat(a.v * b.v); }
  friend vfloat operator/(vfloat a, vfloat b) { return vfloat(a.v / b.v); }
  friend vfloat operator-(vfloat a) { return vfloat(-a.v); }
  friend vmask<N> operator<(vfloat a, vfloat b) { return vmask<N>(a.v < b.v); }
  friend vmask<N> operator<=(vfloat a, vfloat b) { return vmask<N>(a.v <= b.v); }
  friend vmask<N> operator>(vfloat a, vfloat b) { return vmask<N>(a.v > b.v); }
  friend vmask<N> operator>=(vfloat a, vfloat b) { return vmask<N>(a.v >= b.v); }
  friend vmask<N> operator==(vfloat a, vfloat b) { return vmask<N>(a.v == b.v); }
};

/// Two 8-lane halves as one 16-lane vector (see lo_half).
inline vfloat<16> join_halves(vfloat<8> lo, vfloat<8> hi) {
  return vfloat<16>(__builtin_shufflevector(lo.v, hi.v, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15));
}

/// Lane masks: all bits set (true) or clear (false) per lane.
template <int N>
struct vmask {
  using native = typename native_types<N>::i;
  native m;
  vmask() = default;
  explicit vmask(native x) : m(x) {}
  static vmask all_true() { vmask r; for (int i = 0; i < N; ++i) r.m[i] = -1; return r; }
  friend vmask operator&(vmask a, vmask b) { return vmask(a.m & b.m); }
  friend vmask operator|(vmask a, vmask b) { return vmask(a.m | b.m); }
  friend vmask operator~(vmask a) { return vmask(~a.m); }
  bool operator[](int i) const { return m[i] != 0; }

  /// Bit i set where lane i is true.
  unsigned bits() const {
#if defined(__AVX512F__)
    if constexpr (N == 16) {
      __m512i x;
      std::memcpy(&x, &m, sizeof x);
      return _mm512_test_epi32_mask(x, x);
    }
#endif
#if defined(__AVX__)
    if constexpr (N == 8) {
      __m256 x;
      std::memcpy(&x, &m, sizeof x);
      return static_cast<unsigned>(_mm256_movemask_ps(x));
    }
#if !defined(__AVX512F__)
    if constexpr (N == 16) return vmask<8>(lo_half(m)).bits() | vmask<8>(hi_half(m)).bits() << 8;
#endif
#endif
#if defined(__SSE__)
    if constexpr (N == 4) {
      __m128 x;
      std::memcpy(&x, &m, sizeof x);
      return static_cast<unsigned>(_mm_movemask_ps(x));
    }
#endif
    unsigned b = 0;
    for (int i = 0; i < N; ++i) b |= (m[i] != 0 ? 1u : 0u) << i;
    return b;
  }
  bool any() const { return bits() != 0; }
  bool none() const { return bits() == 0; }
  bool all() const { return bits() == (N == 32 ? ~0u : (1u << N) - 1u); }
};

template <int N>
struct vint {
  using native = typename native_types<N>::i;
  native v;
  vint() = default;
  explicit vint(native x) : v(x) {}
  static vint broadcast(std::int32_t x) { vint r; for (int i = 0; i < N; ++i) r.v[i] = x; return r; }
  static vint load(const std::int32_t* p) { vint r; std::memcpy(&r.v, p, sizeof(native)); return r; }
  std::int32_t operator[](int i) const { return v[i]; }
};

/// mask ? a : b per lane.
template <int N>
inline vfloat<N> select(vmask<N> mask, vfloat<N> a, vfloat<N> b) {
#if defined(__SSE4_1__)
  if constexpr (N == 4) {
    __m128 m, x, y;
    std::memcpy(&m, &mask.m, 16); std::memcpy(&x, &a.v, 16); std::memcpy(&y, &b.v, 16);
    const __m128 r = _mm_blendv_ps(y, x, m);
    vfloat<N> out; std::memcpy(&out.v, &r, 16); return out;
  }
#endif
#if defined(__AVX__)
  if constexpr (N == 8) {
    __m256 m, x, y;
    std::memcpy(&m, &mask.m, 32); std::memcpy(&x, &a.v, 32); std::memcpy(&y, &b.v, 32);
    const __m256 r = _mm256_blendv_ps(y, x, m);
    vfloat<N> out; std::memcpy(&out.v, &r, 32); return out;
  }
#if !defined(__AVX512F__)
  if constexpr (N == 16)
    return join_halves(select(vmask<8>(lo_half(mask.m)), vfloat<8>(lo_half(a.v)), vfloat<8>(lo_half(b.v))),
                       select(vmask<8>(hi_half(mask.m)), vfloat<8>(hi_half(a.v)), vfloat<8>(hi_half(b.v))));
#endif
#endif
  typedef typename vmask<N>::native I;
  I ai, bi;
  std::memcpy(&ai, &a.v, sizeof ai);
  std::memcpy(&bi, &b.v, sizeof bi);
  const I r = (mask.m & ai) | (~mask.m & bi);
  vfloat<N> out;
  std::memcpy(&out.v, &r, sizeof r);
  return out;
}

/// a < b ? a : b per lane (x86 minps: NaN in a yields b). Slab tests rely on it.
/// The 16-lane forms take an all-lanes mask with a as the pass-through (the
/// same vminps): GCC 12 warns of the plain intrinsic's _mm512_undefined_ps.
template <int N>
inline vfloat<N> min(vfloat<N> a, vfloat<N> b) {
#if defined(__SSE__)
  if constexpr (N == 4) { __m128 x, y; std::memcpy(&x, &a.v, 16); std::memcpy(&y, &b.v, 16);
    const __m128 r = _mm_min_ps(x, y); vfloat<N> o; std::memcpy(&o.v, &r, 16); return o; }
#endif
#if defined(__AVX__)
  if constexpr (N == 8) { __m256 x, y; std::memcpy(&x, &a.v, 32); std::memcpy(&y, &b.v, 32);
    const __m256 r = _mm256_min_ps(x, y); vfloat<N> o; std::memcpy(&o.v, &r, 32); return o; }
#if !defined(__AVX512F__)
  if constexpr (N == 16)
    return join_halves(min(vfloat<8>(lo_half(a.v)), vfloat<8>(lo_half(b.v))),
                       min(vfloat<8>(hi_half(a.v)), vfloat<8>(hi_half(b.v))));
#endif
#endif
#if defined(__AVX512F__)
  if constexpr (N == 16) { __m512 x, y; std::memcpy(&x, &a.v, 64); std::memcpy(&y, &b.v, 64);
    const __m512 r = _mm512_mask_min_ps(x, 0xffff, x, y); vfloat<N> o; std::memcpy(&o.v, &r, 64); return o; }
#endif
  return select(a < b, a, b);
}
/// a > b ? a : b per lane (x86 maxps: NaN in a yields b).
template <int N>
inline vfloat<N> max(vfloat<N> a, vfloat<N> b) {
#if defined(__SSE__)
  if constexpr (N == 4) { __m128 x, y; std::memcpy(&x, &a.v, 16); std::memcpy(&y, &b.v, 16);
    const __m128 r = _mm_max_ps(x, y); vfloat<N> o; std::memcpy(&o.v, &r, 16); return o; }
#endif
#if defined(__AVX__)
  if constexpr (N == 8) { __m256 x, y; std::memcpy(&x, &a.v, 32); std::memcpy(&y, &b.v, 32);
    const __m256 r = _mm256_max_ps(x, y); vfloat<N> o; std::memcpy(&o.v, &r, 32); return o; }
#if !defined(__AVX512F__)
  if constexpr (N == 16)
    return join_halves(max(vfloat<8>(lo_half(a.v)), vfloat<8>(lo_half(b.v))),
                       max(vfloat<8>(hi_half(a.v)), vfloat<8>(hi_half(b.v))));
#endif
#endif
#if defined(__AVX512F__)
  if constexpr (N == 16) { __m512 x, y; std::memcpy(&x, &a.v, 64); std::memcpy(&y, &b.v, 64);
    const __m512 r = _mm512_mask_max_ps(x, 0xffff, x, y); vfloat<N> o; std::memcpy(&o.v, &r, 64); return o; }
#endif
  return select(a > b, a, b);
}

/// a * b - c per lane: fused (one rounding) where the target has FMA, else
/// a product and a difference (two roundings). Its callers' error bounds
/// hold for either (bvh8's slab test: see Bvh8::traverse_from).
template <int N>
inline vfloat<N> fmsub(vfloat<N> a, vfloat<N> b, vfloat<N> c) {
#if defined(__FMA__)
  if constexpr (N == 4) { __m128 x, y, z; std::memcpy(&x, &a.v, 16); std::memcpy(&y, &b.v, 16); std::memcpy(&z, &c.v, 16);
    const __m128 r = _mm_fmsub_ps(x, y, z); vfloat<N> o; std::memcpy(&o.v, &r, 16); return o; }
  if constexpr (N == 8) { __m256 x, y, z; std::memcpy(&x, &a.v, 32); std::memcpy(&y, &b.v, 32); std::memcpy(&z, &c.v, 32);
    const __m256 r = _mm256_fmsub_ps(x, y, z); vfloat<N> o; std::memcpy(&o.v, &r, 32); return o; }
#if defined(__AVX512F__)
  if constexpr (N == 16) { __m512 x, y, z; std::memcpy(&x, &a.v, 64); std::memcpy(&y, &b.v, 64); std::memcpy(&z, &c.v, 64);
    const __m512 r = _mm512_fmsub_ps(x, y, z); vfloat<N> o; std::memcpy(&o.v, &r, 64); return o; }
#endif
#endif
  return a * b - c;
}

template <int N>
inline vfloat<N> abs(vfloat<N> a) {
  typedef typename vmask<N>::native I;
  I ai;
  std::memcpy(&ai, &a.v, sizeof ai);
  ai &= 0x7fffffff;
  vfloat<N> out;
  std::memcpy(&out.v, &ai, sizeof ai);
  return out;
}

/// base[index[i]] in lane i (each must be a readable float): one gather
/// instruction on AVX2 / AVX-512, else a lane loop.
template <int N>
inline vfloat<N> gather(const float* base, vint<N> index) {
#if defined(__AVX2__)
  if constexpr (N == 4) { __m128i i; std::memcpy(&i, &index.v, 16);
    const __m128 r = _mm_i32gather_ps(base, i, 4); vfloat<N> o; std::memcpy(&o.v, &r, 16); return o; }
  if constexpr (N == 8) { __m256i i; std::memcpy(&i, &index.v, 32);
    const __m256 r = _mm256_i32gather_ps(base, i, 4); vfloat<N> o; std::memcpy(&o.v, &r, 32); return o; }
#endif
#if defined(__AVX512F__)
  if constexpr (N == 16) { __m512i i; std::memcpy(&i, &index.v, 64);
    const __m512 r = _mm512_mask_i32gather_ps(_mm512_setzero_ps(), 0xffff, i, base, 4);
    vfloat<N> o; std::memcpy(&o.v, &r, 64); return o; }
#endif
  vfloat<N> o;
  for (int i = 0; i < N; ++i) o.v[i] = base[index.v[i]];
  return o;
}

/// out[a] lane i = xyz[3 * index[i] + a], a = 0, 1, 2: N points of packed
/// xyz floats (index[i] >= 0 and 3 * index[i] in int's range). With AVX and
/// 4 lanes, one masked 4-float load per point (nothing past its z is read, so
/// the last point of an array is safe) and a 4x4 transpose; else three
/// gathers (a lane loop without AVX2). On an AVX2 AMD EPYC, whose gathers
/// are microcoded, the loads made the refit of packs of 4 1.3-1.8x faster;
/// for 8 lanes (two points per register, the same transpose per half) they
/// gained nothing over the gathers (docs/results/refit.md).
template <int N>
inline void gather_xyz(const float* xyz, const std::int32_t* index, vfloat<N> out[3]) {
#if defined(__AVX__)
  if constexpr (N == 4) {
    const __m128i keep = _mm_setr_epi32(-1, -1, -1, 0);
    auto point = [&](int i) { return _mm_maskload_ps(xyz + 3 * index[i], keep); };
    const __m128 r0 = point(0), r1 = point(1), r2 = point(2), r3 = point(3);
    const __m128 t0 = _mm_unpacklo_ps(r0, r1), t1 = _mm_unpacklo_ps(r2, r3);  // x0 x1 y0 y1, x2 x3 y2 y3
    const __m128 t2 = _mm_unpackhi_ps(r0, r1), t3 = _mm_unpackhi_ps(r2, r3);  // z0 z1 - -, z2 z3 - -
    const __m128 r[3] = {_mm_movelh_ps(t0, t1), _mm_movehl_ps(t1, t0), _mm_movelh_ps(t2, t3)};
    for (int a = 0; a < 3; ++a) std::memcpy(&out[a].v, &r[a], 16);
    return;
  }
#endif
  const vint<N> at(vint<N>::load(index).v * 3);
  for (int a = 0; a < 3; ++a) out[a] = gather(xyz + a, at);
}

/// One point p[0..2] as lanes x, y, z, 0 (nothing past p[2] is read), and
/// lanes x, y, z of `a` stored to p[0..2] (nothing past p[2] is written): a
/// triangle's corner at a time, for loops over single triangles (Bvh::refit)
/// that would otherwise move and bound each coordinate on its own.
/// With SSE: an 8-byte and a 4-byte load (a 12-byte memcpy into the vector
/// went through the stack, a store-forwarding stall per point that made
/// Bvh::refit 2-3x slower than its scalar form).
inline vfloat<4> load_xyz(const float* p) {
  vfloat<4> out;
#if defined(__SSE__)
  const __m128 xy = _mm_castpd_ps(_mm_load_sd(reinterpret_cast<const double*>(p)));  // x y 0 0
  const __m128 r = _mm_movelh_ps(xy, _mm_load_ss(p + 2));                               // x y z 0
  std::memcpy(&out.v, &r, 16);
#else
  out = vfloat<4>::broadcast(0.0f);
  for (int i = 0; i < 3; ++i) out.v[i] = p[i];
#endif
  return out;
}
inline void store_xyz(float* p, vfloat<4> a) {
#if defined(__SSE__)
  __m128 r;
  std::memcpy(&r, &a.v, 16);
  _mm_store_sd(reinterpret_cast<double*>(p), _mm_castps_pd(r));
  _mm_store_ss(p + 2, _mm_movehl_ps(r, r));
#else
  for (int i = 0; i < 3; ++i) p[i] = a.v[i];
#endif
}

/// Each lane converted to int, rounding toward zero like static_cast (lanes
/// must lie in int's range).
template <int N>
inline vint<N> truncate(vfloat<N> a) {
  return vint<N>(__builtin_convertvector(a.v, typename vint<N>::native));
}

/// One lane from all by `op` (min or max above): log2(N) lane-parallel steps
/// on halves instead of a chain of N - 1. Lanes must not be NaN.
template <int N, class Op>
inline float reduce(vfloat<N> a, Op op) {
  if constexpr (N == 16) {
    return reduce(op(vfloat<8>(__builtin_shufflevector(a.v, a.v, 0, 1, 2, 3, 4, 5, 6, 7)),
                     vfloat<8>(__builtin_shufflevector(a.v, a.v, 8, 9, 10, 11, 12, 13, 14, 15))),
                  op);
  } else if constexpr (N == 8) {
    return reduce(op(vfloat<4>(__builtin_shufflevector(a.v, a.v, 0, 1, 2, 3)),
                     vfloat<4>(__builtin_shufflevector(a.v, a.v, 4, 5, 6, 7))),
                  op);
  } else {
    const vfloat<4> m = op(a, vfloat<4>(__builtin_shufflevector(a.v, a.v, 2, 3, 0, 1)));
    return op(m, vfloat<4>(__builtin_shufflevector(m.v, m.v, 1, 0, 3, 2)))[0];
  }
}

/// Smallest lane (lanes must not be NaN).
template <int N>
inline float reduce_min(vfloat<N> a) {
  return reduce(a, [](auto x, auto y) { return min(x, y); });
}

/// Largest lane (lanes must not be NaN).
template <int N>
inline float reduce_max(vfloat<N> a) {
  return reduce(a, [](auto x, auto y) { return max(x, y); });
}

/// Index of the lowest set bit (bits != 0).
inline int first_bit(unsigned bits) { return __builtin_ctz(bits); }
inline int popcount(unsigned bits) { return __builtin_popcount(bits); }

}  // namespace atracer::simd
