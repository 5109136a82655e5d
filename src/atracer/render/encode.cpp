// The 8-bit sRGB encoding of linear radiance (renderer.h: encode_reference,
// encode, encode_pixel, encode_image), split out of renderer.cpp.
#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "atracer/render/renderer.h"
#include "atracer/util/error.h"

namespace atracer {

std::uint8_t encode_reference(float linear) {
  const float c = std::clamp(linear, 0.0f, 1.0f);
  if (std::isnan(c)) return 0;  // as lround's out-of-range result cast to 8 bits has always made it
  return static_cast<std::uint8_t>(std::lround(std::pow(c, 1.0f / 2.2f) * 255.0f));
}

namespace {

/// thresholds[k] (k = 1..255) is the smallest float that encode_reference()
/// takes to k or above (thresholds[256] = infinity). They are found once by
/// bisection over the bit patterns of [0, 1], which order as the floats do.
/// first[j] is the byte of j / kBuckets, where bucket j = [j, j + 1) /
/// kBuckets starts (multiplying by a power of two is exact), so a value's
/// byte is its bucket's first byte stepped up past the thresholds it reaches:
/// one compare in most buckets, at most 6 in the first. That is
/// encode_reference()'s byte without a pow per channel: a frame's three powf
/// and lroundf per pixel were 22% of a 384x384 raycast frame of the hand with
/// bvh8, and an 8-step binary search over the thresholds was slower still.
struct EncodeTable {
  static constexpr unsigned kBuckets = 4096;
  float thresholds[257];
  std::uint8_t first[kBuckets];
  [[gnu::noinline]] EncodeTable() {
    thresholds[0] = 0.0f;
    thresholds[256] = std::numeric_limits<float>::infinity();
    const std::uint32_t one = std::bit_cast<std::uint32_t>(1.0f);
    std::uint32_t lo = 0;
    for (unsigned k = 1; k < 256; ++k) {
      std::uint32_t hi = one;  // encode_reference(1) = 255 >= k
      while (lo < hi) {
        const std::uint32_t mid = lo + (hi - lo) / 2;
        if (encode_reference(std::bit_cast<float>(mid)) >= k) hi = mid;
        else lo = mid + 1;
      }
      thresholds[k] = std::bit_cast<float>(lo);
    }
    for (unsigned j = 0; j < kBuckets; ++j) first[j] = encode_reference(static_cast<float>(j) / kBuckets);
  }
};

const EncodeTable& encode_table() {
  static const EncodeTable table;  // built at first use, whichever static initialiser that is in
  return table;
}

inline std::uint8_t encode_with(const EncodeTable& e, float linear, ToneMap tm) {
  if (tm == ToneMap::Reinhard) linear = linear / (1.0f + linear);
  if (!(linear > 0.0f)) return 0;  // zero, negative or NaN
  if (linear >= 1.0f) return 255;
  unsigned k = e.first[static_cast<unsigned>(linear * EncodeTable::kBuckets)];
  while (linear >= e.thresholds[k + 1]) ++k;
  return static_cast<std::uint8_t>(k);
}

}  // namespace

std::uint8_t encode(float linear, ToneMap tm) { return encode_with(encode_table(), linear, tm); }

void encode_pixel(const Vec3& c, ToneMap tm, std::uint8_t* out) {
  const EncodeTable& e = encode_table();
  out[0] = encode_with(e, c.x, tm);
  out[1] = encode_with(e, c.y, tm);
  out[2] = encode_with(e, c.z, tm);
}

Image encode_image(const std::vector<Vec3>& linear, unsigned width, unsigned height, ToneMap tm) {
  if (linear.size() != static_cast<std::size_t>(width) * height) throw Error("encode_image: the pixel count is not width x height");
  Image image(width, height);
  for (std::size_t p = 0; p < linear.size(); ++p) encode_pixel(linear[p], tm, &image.rgb[3 * p]);
  return image;
}

}  // namespace atracer
