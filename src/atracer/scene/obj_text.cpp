#include "atracer/scene/obj_text.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "atracer/core/ray.h"
#include "atracer/util/aligned.h"
#include "atracer/util/file_io.h"
#include "atracer/util/parallel.h"

namespace atracer {
namespace {

bool is_blank(char c) { return c == ' ' || c == '\t'; }
bool is_digit(char c) { return c >= '0' && c <= '9'; }

/// tinyobjloader's tryParseDouble on a token that is [+-]digits[.digits]
/// [e[+-]digits] (at most 4 exponent digits), false for any other token. The
/// arithmetic is tinyobjloader's step for step (the project compiles without
/// FMA contraction, as the packaged library is built), so the float is
/// the one tinyobjloader gives.
bool parse_number(const char* s, const char* end, float& out) {
  const char* p = s;
  bool negative = false;
  if (p < end && (*p == '+' || *p == '-')) negative = *p++ == '-';
  if (p == end || !is_digit(*p)) return false;
  double mantissa = 0.0;
  while (p < end && is_digit(*p)) {
    mantissa *= 10;
    mantissa += static_cast<int>(*p++ - '0');
  }
  if (p < end && *p == '.') {
    ++p;
    static const double pow_lut[] = {1.0, 0.1, 0.01, 0.001, 0.0001, 0.00001, 0.000001, 0.0000001};
    constexpr int kLut = sizeof pow_lut / sizeof pow_lut[0];
    for (int read = 1; p < end && is_digit(*p); ++read, ++p)
      mantissa += static_cast<int>(*p - '0') * (read < kLut ? pow_lut[read] : std::pow(10.0, -read));
  }
  int exponent = 0;
  if (p < end && (*p == 'e' || *p == 'E')) {
    ++p;
    bool exp_negative = false;
    if (p < end && (*p == '+' || *p == '-')) exp_negative = *p++ == '-';
    int digits = 0;
    // Past 4 digits the number is not the fast path's (the generic reader
    // names it); they are counted, not accumulated, which would overflow.
    for (; p < end && is_digit(*p); ++p, ++digits)
      if (digits < 4) exponent = exponent * 10 + (*p - '0');
    if (digits == 0 || digits > 4) return false;
    if (exp_negative) exponent = -exponent;
  }
  if (p != end) return false;
  const double value = (negative ? -1 : 1) * (exponent ? std::ldexp(mantissa * std::pow(5.0, exponent), exponent) : mantissa);
  out = static_cast<float>(value);
  return std::isfinite(out) && std::fabs(out) <= 1e38f;
}

/// The next token of [p, end): skips blanks, then up to the next blank.
bool next_token(const char*& p, const char* end, const char*& b, const char*& e) {
  while (p < end && is_blank(*p)) ++p;
  if (p == end) return false;
  b = p;
  while (p < end && !is_blank(*p)) ++p;
  e = p;
  return true;
}

/// A positive whole number of 1 to 9 digits, [b, e) whole.
bool parse_index(const char* b, const char* e, std::int32_t& out) {
  if (e <= b || e - b > 9) return false;
  std::int32_t v = 0;
  for (const char* p = b; p < e; ++p) {
    if (!is_digit(*p)) return false;
    v = v * 10 + (*p - '0');
  }
  out = v;
  return v > 0;
}

/// A chunk's own array: large ones fault in by 2 MiB as they grow.
template <class T>
using ChunkArray = AlignedVector<T>;

/// What one chunk of whole lines holds: its numbers, and its faces fanned
/// into triangles as the tinyobjloader path's triangulate() fans them (0, k, k+1).
struct Chunk {
  ChunkArray<float> v, vt, vn;
  ChunkArray<std::uint32_t> tv, tvt, tvn;  ///< 3 a triangle: 0-based vertex, texture coordinate and normal indices.
  /// Per triangle: which of this chunk's usemtl lines is in effect, from 1 (0: the one before the chunk).
  ChunkArray<std::uint32_t> tusemtl;
  std::vector<std::string> material_lines;
  std::vector<std::size_t> material_line_numbers;  ///< Within the chunk, from 1.
  std::size_t lines = 0;                            ///< Lines read so far.
  std::uint32_t usemtls = 0;
  std::int32_t max_v = 0, max_vt = 0, max_vn = 0;  ///< Largest 1-based index of each kind.
  /// Every corner so far has a texture coordinate (else tvt is dropped: the
  /// file's are); some corner has a normal (tvn is kept from the first).
  bool all_vt = true, any_vn = false;
  bool ok = true;

  /// Reads a line [p, end) (its end removed); false where the fast path does not apply.
  bool line(const char* p, const char* end) {
    const char* const start = p;
    const char *kb = nullptr, *ke = nullptr;
    if (!next_token(p, end, kb, ke) || *kb == '#') return true;
    const std::string_view key(kb, static_cast<std::size_t>(ke - kb));
    auto numbers = [&](ChunkArray<float>& into, int n) {
      for (int i = 0; i < n; ++i) {
        const char *b = nullptr, *e = nullptr;
        float x = 0.0f;
        if (!next_token(p, end, b, e) || !parse_number(b, e, x)) return false;
        into.push_back(x);
      }
      return true;
    };
    if (key == "v") return numbers(v, 3);
    if (key == "vt") return numbers(vt, 2);
    if (key == "vn") return numbers(vn, 3);
    if (key == "f" || key == "fo") return face(p, end);  // `fo`: the obsolete keyword, read as `f`
    auto keep = [&] {
      material_lines.emplace_back(start, static_cast<std::size_t>(end - start));
      material_line_numbers.push_back(lines);
      return true;
    };
    if (key == "usemtl") {
      ++usemtls;
      return keep();
    }
    if (key == "mtllib") return keep();
    if (key == "g") {  // tinyobjloader warns, with the line's number, of a group without a name
      const char *b = nullptr, *e = nullptr;
      return next_token(p, end, b, e) || keep();
    }
    return key == "o" || key == "s";
  }

  bool face(const char* p, const char* end) {
    std::int32_t corner[255][3];  // 1-based v, vt, vn (0: none)
    unsigned n = 0;
    bool face_vn = false;
    const char *b = nullptr, *e = nullptr;
    while (next_token(p, end, b, e)) {
      if (n == 255) return false;
      // v, v/vt, v/vt/vn or v//vn
      const char* s1 = std::find(b, e, '/');
      std::int32_t iv = 0, it = 0, in = 0;
      if (!parse_index(b, s1, iv)) return false;
      if (s1 != e) {
        const char* s2 = std::find(s1 + 1, e, '/');
        if (s2 == e) {
          if (!parse_index(s1 + 1, e, it)) return false;
        } else {
          if (s2 > s1 + 1 && !parse_index(s1 + 1, s2, it)) return false;
          if (!parse_index(s2 + 1, e, in)) return false;
        }
      }
      corner[n][0] = iv;
      corner[n][1] = it;
      corner[n][2] = in;
      max_v = std::max(max_v, iv);
      max_vt = std::max(max_vt, it);
      max_vn = std::max(max_vn, in);
      face_vn |= in > 0;
      ++n;
    }
    if (n < 3) return false;
    const bool had_vt = all_vt;
    for (unsigned c = 0; c < n && all_vt; ++c) all_vt = corner[c][1] > 0;
    if (had_vt && !all_vt) ChunkArray<std::uint32_t>().swap(tvt);  // the file has none
    if (face_vn && !any_vn) {
      any_vn = true;
      tvn.assign(tv.size(), kInvalidId);
    }
    for (unsigned k = 1; k + 1 < n; ++k) {
      for (const unsigned c : {0u, k, k + 1}) {
        tv.push_back(static_cast<std::uint32_t>(corner[c][0] - 1));
        if (all_vt) tvt.push_back(static_cast<std::uint32_t>(corner[c][1] - 1));
        if (any_vn) tvn.push_back(corner[c][2] > 0 ? static_cast<std::uint32_t>(corner[c][2] - 1) : kInvalidId);
      }
      tusemtl.push_back(usemtls);
    }
    return true;
  }

  void read(const char* p, const char* end, const std::string& path) {
    while (p < end) {
      const char* nl = static_cast<const char*>(std::memchr(p, '\n', static_cast<std::size_t>(end - p)));
      const char* next = nl ? nl + 1 : end;
      const char* le = nl ? nl : end;
      if (le > p && le[-1] == '\r') --le;
      // A lone CR ends a line for tinyobjloader and the checks: not read here.
      ++lines;
      if ((le > p && std::memchr(p, '\r', static_cast<std::size_t>(le - p))) || !line(p, le)) {
        ok = false;
        return;
      }
      if ((lines & 0xffff) == 0) check_interrupt(path);
      p = next;
    }
  }
};

}  // namespace

std::optional<ObjText> read_obj_text(std::string_view text, const std::string& path, unsigned threads) {
  if (std::memchr(text.data(), '\0', text.size())) return std::nullopt;  // the checks name the byte
  // Chunks of whole lines, a 32nd of the file each, 1 to 16 MiB (the cuts
  // do not depend on `threads`, and the result not on the cuts). Chunks of
  // megabytes have arrays large enough for huge pages: at 1 MiB each, the
  // many small arrays a 258 MB file's chunks grew by doubling faulted in by
  // 4 KiB (a third of its load).
  const std::size_t kChunk = std::clamp(text.size() / 32, std::size_t{1} << 20, std::size_t{16} << 20);
  std::vector<std::size_t> cuts{0};
  while (cuts.back() < text.size()) {
    std::size_t c = std::min(text.size(), cuts.back() + kChunk);
    if (c < text.size()) {
      const std::size_t nl = text.find('\n', c);
      c = nl == std::string_view::npos ? text.size() : nl + 1;
    }
    cuts.push_back(c);
  }
  const std::size_t n = cuts.size() - 1;
  std::vector<Chunk> chunks(n);
  parallel_for(n, std::max(1u, threads), [&](std::size_t c, unsigned) {
    chunks[c].read(text.data() + cuts[c], text.data() + cuts[c + 1], path);
  });
  ObjText out;
  std::size_t v = 0, vt = 0, vn = 0, triangles = 0;
  std::int32_t max_v = 0, max_vt = 0, max_vn = 0;
  for (const Chunk& c : chunks) {
    if (!c.ok) return std::nullopt;
    v += c.v.size();
    vt += c.vt.size();
    vn += c.vn.size();
    triangles += c.tusemtl.size();
    max_v = std::max(max_v, c.max_v);
    max_vt = std::max(max_vt, c.max_vt);
    max_vn = std::max(max_vn, c.max_vn);
    out.has_texcoords &= c.all_vt;
    out.has_normals |= c.any_vn;
  }
  // Every index within what the file defines (the checks name the line of one that is not).
  if (triangles == 0 || static_cast<std::size_t>(max_v) > v / 3 || static_cast<std::size_t>(max_vt) > vt / 2 ||
      static_cast<std::size_t>(max_vn) > vn / 3)
    return std::nullopt;
  // Each chunk's part of the whole, then every chunk copied into its place in parallel.
  std::vector<std::size_t> at_v(n + 1), at_vt(n + 1), at_vn(n + 1), at_t(n + 1);
  std::vector<std::uint32_t> usemtls_before(n);
  std::size_t lines = 0;
  std::uint32_t usemtls = 0;
  for (std::size_t c = 0; c < n; ++c) {
    at_v[c + 1] = at_v[c] + chunks[c].v.size();
    at_vt[c + 1] = at_vt[c] + chunks[c].vt.size();
    at_vn[c + 1] = at_vn[c] + chunks[c].vn.size();
    at_t[c + 1] = at_t[c] + chunks[c].tusemtl.size();
    usemtls_before[c] = usemtls;
    usemtls += chunks[c].usemtls;
    for (std::size_t k = 0; k < chunks[c].material_lines.size(); ++k) {
      out.material_lines.push_back(chunks[c].material_lines[k]);
      out.material_line_numbers.push_back(lines + chunks[c].material_line_numbers[k]);
    }
    lines += chunks[c].lines;
  }
  auto sized = []<class T>(std::vector<T>& a, std::size_t size) {
    reserve_filled(a, size);
    a.resize(size);
  };
  sized(out.vertices, v);
  sized(out.texcoords, vt);
  sized(out.normals, vn);
  sized(out.indices, 3 * triangles);
  if (out.has_texcoords) sized(out.texcoord_indices, 3 * triangles);
  if (out.has_normals) sized(out.normal_indices, 3 * triangles);
  sized(out.usemtl, triangles);
  parallel_for(n, std::max(1u, threads), [&](std::size_t k, unsigned) {
    Chunk& c = chunks[k];
    std::copy(c.v.begin(), c.v.end(), out.vertices.begin() + static_cast<std::ptrdiff_t>(at_v[k]));
    std::copy(c.vt.begin(), c.vt.end(), out.texcoords.begin() + static_cast<std::ptrdiff_t>(at_vt[k]));
    std::copy(c.vn.begin(), c.vn.end(), out.normals.begin() + static_cast<std::ptrdiff_t>(at_vn[k]));
    const auto t = static_cast<std::ptrdiff_t>(3 * at_t[k]);
    std::copy(c.tv.begin(), c.tv.end(), out.indices.begin() + t);
    if (out.has_texcoords) std::copy(c.tvt.begin(), c.tvt.end(), out.texcoord_indices.begin() + t);
    if (out.has_normals && c.any_vn) std::copy(c.tvn.begin(), c.tvn.end(), out.normal_indices.begin() + t);
    if (out.has_normals && !c.any_vn)
      std::fill(out.normal_indices.begin() + t, out.normal_indices.begin() + static_cast<std::ptrdiff_t>(3 * at_t[k + 1]), kInvalidId);
    // A triangle before its chunk's first usemtl is under the last one before the chunk.
    std::transform(c.tusemtl.begin(), c.tusemtl.end(), out.usemtl.begin() + static_cast<std::ptrdiff_t>(at_t[k]),
                   [&](std::uint32_t u) { return usemtls_before[k] + u; });
    c = Chunk();  // its memory back at once
  });
  return out;
}

}  // namespace atracer
