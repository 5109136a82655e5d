#include "atracer/scene/texture.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>

#include "atracer/util/error.h"
#include "atracer/util/file_io.h"
#include "atracer/util/memory.h"
#include "stb_image.h"

namespace atracer {

Texture::Texture(int width, int height, const std::vector<unsigned char>& rgb) : width_(width), height_(height) {
  if (width <= 0 || height <= 0 || rgb.size() / 3 != static_cast<std::size_t>(width) * height || rgb.size() % 3)
    throw Error("texture: size does not match its texel count");
  texels_.resize(rgb.size() / 3);
  for (std::size_t i = 0; i < texels_.size(); ++i)
    texels_[i] = rgb[3 * i] | static_cast<std::uint32_t>(rgb[3 * i + 1]) << 8 | static_cast<std::uint32_t>(rgb[3 * i + 2]) << 16;
}

namespace {

/// Binary PPM/PGM (P6/P5), decoded here: Debian's stb_image accepts pixel data cut
/// short (garbage) and ignores a maxval other than 255 or 65535 (a white image of
/// maxval 15 came out nearly black). Values are rescaled from [0, maxval] to [0, 255].
/// Returns false for any other format.
bool decode_binary_pnm(const std::string& path, const std::string& file, std::vector<unsigned char>& rgb, int& width,
                       int& height, std::size_t extra_bytes_per_pixel) {
  const bool pnm = file.size() >= 2 && file[0] == 'P' && (file[1] == '5' || file[1] == '6');
  if (!pnm) return false;
  std::size_t pos = 2;
  long values[3] = {0, 0, 0};
  for (long& value : values) {
    for (;;) {  // whitespace and comments
      while (pos < file.size() && std::isspace(static_cast<unsigned char>(file[pos]))) ++pos;
      if (pos >= file.size() || file[pos] != '#') break;
      while (pos < file.size() && file[pos] != '\n') ++pos;
    }
    if (pos >= file.size() || !std::isdigit(static_cast<unsigned char>(file[pos]))) throw Error(path, 0, "bad PNM header");
    while (pos < file.size() && std::isdigit(static_cast<unsigned char>(file[pos]))) {
      value = value * 10 + (file[pos++] - '0');
      if (value > 1000000) throw Error(path, 0, "bad PNM header");
    }
  }
  if (values[0] == 0 || values[1] == 0) throw Error(path, 0, "PNM image of size " + std::to_string(values[0]) + "x" + std::to_string(values[1]));
  if (values[2] < 1 || values[2] > 65535) throw Error(path, 0, "PNM maxval " + std::to_string(values[2]) + " is outside [1, 65535]");
  const std::size_t data_start = pos + 1;  // one whitespace byte ends the header
  const long channels = file[1] == '6' ? 3 : 1, bytes = values[2] > 255 ? 2 : 1;
  const auto pixels = static_cast<std::size_t>(values[0] * values[1]);
  const auto need = pixels * static_cast<std::size_t>(channels * bytes);
  const std::size_t have = file.size() > data_start ? file.size() - data_start : 0;
  if (have < need)
    throw Error(path, 0, "truncated PNM: the header promises " + std::to_string(need) + " bytes of pixels, the file has " +
                             std::to_string(have));
  require_memory(static_cast<std::uint64_t>(pixels) * (3 + extra_bytes_per_pixel),
                 "decoding this " + std::to_string(values[0]) + "x" + std::to_string(values[1]) + " image", path);
  const auto* d = reinterpret_cast<const unsigned char*>(file.data() + data_start);
  const double scale = 255.0 / static_cast<double>(values[2]);
  rgb.resize(pixels * 3);
  for (std::size_t i = 0; i < pixels; ++i)
    for (long c = 0; c < 3; ++c) {
      const std::size_t sample = i * static_cast<std::size_t>(channels) + static_cast<std::size_t>(channels == 3 ? c : 0);
      const unsigned v = bytes == 2 ? (static_cast<unsigned>(d[2 * sample]) << 8) | d[2 * sample + 1] : d[sample];
      rgb[3 * i + static_cast<std::size_t>(c)] = static_cast<unsigned char>(std::lround(std::min(v, static_cast<unsigned>(values[2])) * scale));
    }
  width = static_cast<int>(values[0]);
  height = static_cast<int>(values[1]);
  return true;
}

}  // namespace

std::vector<unsigned char> decode_image_rgb8(const std::string& path, int& width, int& height, std::size_t extra_bytes_per_pixel) {
  const std::string file = read_input_file(path, "image file");
  if (std::vector<unsigned char> rgb; decode_binary_pnm(path, file, rgb, width, height, extra_bytes_per_pixel)) return rgb;
  if (file.size() > static_cast<std::size_t>(std::numeric_limits<int>::max())) throw Error(path, 0, "image file too large");
  const auto* bytes = reinterpret_cast<const stbi_uc*>(file.data());
  const int len = static_cast<int>(file.size());
  int w = 0, h = 0, n = 0;
  if (!stbi_info_from_memory(bytes, len, &w, &h, &n) || w <= 0 || h <= 0)
    throw Error(path, 0, std::string("cannot read image: ") + stbi_failure_reason());
  // Decoding allocates width x height x 4 bytes (stb's working copy) before we see a pixel:
  // a small compressed file can promise gigabytes, so check first.
  const std::uint64_t pixels = static_cast<std::uint64_t>(w) * static_cast<std::uint64_t>(h);
  require_memory(pixels * (4 + 3 + extra_bytes_per_pixel),
                 "decoding this " + std::to_string(w) + "x" + std::to_string(h) + " image", path);
  std::unique_ptr<unsigned char, void (*)(void*)> data(stbi_load_from_memory(bytes, len, &w, &h, &n, 3), stbi_image_free);
  if (!data) throw Error(path, 0, std::string("cannot read image: ") + stbi_failure_reason());
  width = w;
  height = h;
  std::vector<unsigned char> rgb(static_cast<std::size_t>(pixels) * 3);
  std::copy(data.get(), data.get() + rgb.size(), rgb.begin());
  return rgb;
}

Texture Texture::load(const std::string& path) {
  int w = 0, h = 0;
  const std::vector<unsigned char> px = decode_image_rgb8(path, w, h, sizeof(std::uint32_t));
  return Texture(w, h, px);
}

Texture::Footprint Texture::footprint(Vec2 uv) const {
  // Texel centres sit at half-integer coordinates; v = 0 is the bottom row.
  // Repeat first (in double, exact for any float): a coordinate near 3e38 times the width
  // overflows to inf, and inf must never reach a conversion to an integer (found by UBSan).
  auto repeat = [](float t) {
    if (!std::isfinite(t)) return 0.0;
    const double r = static_cast<double>(t) - std::floor(static_cast<double>(t));
    return r >= 1.0 ? 0.0 : r;
  };
  const float x = static_cast<float>(repeat(uv.x) * width_) - 0.5f;
  const float y = static_cast<float>((1.0 - repeat(uv.y)) * height_) - 0.5f;
  const float fx = std::floor(x), fy = std::floor(y);
  // x and y lie in [-0.5, n - 0.5], so ix is in [-1, n - 1] and ix + 1 in [0, n]:
  // a compare instead of a division (four 64-bit divisions were most of a
  // lookup's time, and a raycast frame of the BART kitchen does two lookups a hit).
  auto wrap = [](long i, int n) {
    if (i >= 0 && i < n) return static_cast<int>(i);
    if (i == -1) return n - 1;
    if (i == n) return 0;
    const long m = i % n;  // not reached for n below 2^22; kept for any float rounding
    return static_cast<int>(m < 0 ? m + n : m);
  };
  const long ix = static_cast<long>(fx), iy = static_cast<long>(fy);
  return {wrap(ix, width_), wrap(ix + 1, width_), wrap(iy, height_), wrap(iy + 1, height_), x - fx, y - fy};
}

Vec3 Texture::sample(Vec2 uv) const {
  const Footprint f = footprint(uv);
  const float ax = f.ax, ay = f.ay;
  return (texel(f.x0, f.y0) * (1 - ax) + texel(f.x1, f.y0) * ax) * (1 - ay) +
         (texel(f.x0, f.y1) * (1 - ax) + texel(f.x1, f.y1) * ax) * ay;
}

void Texture::prefetch(Vec2 uv) const {
  const Footprint f = footprint(uv);
  const std::uint32_t* row0 = texels_.data() + static_cast<std::size_t>(f.y0) * width_;
  const std::uint32_t* row1 = texels_.data() + static_cast<std::size_t>(f.y1) * width_;
  __builtin_prefetch(row0 + f.x0);
  __builtin_prefetch(row0 + f.x1);
  __builtin_prefetch(row1 + f.x0);
  __builtin_prefetch(row1 + f.x1);
}

}  // namespace atracer
