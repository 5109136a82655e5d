#include "atracer/scene/texture.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <string_view>

#include "atracer/util/error.h"
#include "atracer/util/file_io.h"
#include "atracer/util/memory.h"
#include "atracer/util/parse.h"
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

/// The line of byte `pos` (1-based), for errors in the text parts of a PNM file.
std::size_t line_at(const std::string& file, std::size_t pos) {
  const auto end = file.begin() + static_cast<std::ptrdiff_t>(std::min(pos, file.size()));
  return 1 + static_cast<std::size_t>(std::count(file.begin(), end, '\n'));
}

/// Skips whitespace and '#' comments (to the end of their line).
void skip_space_and_comments(const std::string& file, std::size_t& pos) {
  for (;;) {
    while (pos < file.size() && std::isspace(static_cast<unsigned char>(file[pos]))) ++pos;
    if (pos >= file.size() || file[pos] != '#') return;
    while (pos < file.size() && file[pos] != '\n') ++pos;
  }
}

/// PPM/PGM, binary (P6/P5) and plain text (P3/P2), decoded here: Debian's
/// stb_image accepts binary pixel data cut short (garbage), ignores a maxval
/// other than 255 or 65535 (a white image of maxval 15 came out nearly black)
/// and reads no plain PNM at all. Values are rescaled from [0, maxval] to
/// [0, 255]. Returns false for any other format.
bool decode_pnm(const std::string& path, const std::string& file, std::vector<unsigned char>& rgb, int& width,
                int& height, std::size_t extra_bytes_per_pixel) {
  const bool pnm = file.size() >= 2 && file[0] == 'P' && std::string_view("2356").find(file[1]) != std::string_view::npos;
  if (!pnm) return false;
  const bool plain = file[1] == '2' || file[1] == '3';
  std::size_t pos = 2;
  long values[3] = {0, 0, 0};
  for (long& value : values) {
    skip_space_and_comments(file, pos);
    if (pos >= file.size() || !std::isdigit(static_cast<unsigned char>(file[pos])))
      throw Error(path, plain ? line_at(file, pos) : 0, "bad PNM header");
    while (pos < file.size() && std::isdigit(static_cast<unsigned char>(file[pos]))) {
      value = value * 10 + (file[pos++] - '0');
      if (value > 1000000) throw Error(path, plain ? line_at(file, pos) : 0, "bad PNM header");
    }
  }
  if (values[0] == 0 || values[1] == 0) throw Error(path, 0, "PNM image of size " + std::to_string(values[0]) + "x" + std::to_string(values[1]));
  if (values[2] < 1 || values[2] > 65535) throw Error(path, 0, "PNM maxval " + std::to_string(values[2]) + " is outside [1, 65535]");
  const long channels = file[1] == '6' || file[1] == '3' ? 3 : 1, bytes = values[2] > 255 ? 2 : 1;
  const auto pixels = static_cast<std::size_t>(values[0] * values[1]);
  const auto maxval = static_cast<unsigned>(values[2]);
  const double scale = 255.0 / static_cast<double>(maxval);
  auto scaled = [&](unsigned v) { return static_cast<unsigned char>(std::lround(std::min(v, maxval) * scale)); };
  if (plain) {
    // Samples in decimal, separated by whitespace (comments allowed, as netpbm reads them).
    const std::size_t samples = pixels * static_cast<std::size_t>(channels), data_start = pos;
    auto count_samples = [&] {  // for the message: how many whole samples the file holds
      std::size_t n = 0, at = data_start;
      for (;;) {
        skip_space_and_comments(file, at);
        if (at >= file.size() || !std::isdigit(static_cast<unsigned char>(file[at]))) return n;
        while (at < file.size() && std::isdigit(static_cast<unsigned char>(file[at]))) ++at;
        ++n;
      }
    };
    auto truncated = [&] {
      const std::size_t last = file.find_last_not_of(" \t\r\n");  // the line of the last sample
      return Error(path, line_at(file, last), "truncated plain PNM: the header promises " + std::to_string(samples) +
                                                  " samples, the file has " + std::to_string(count_samples()));
    };
    // Each sample takes a digit and a separator: check before allocating what the header claims.
    if (samples > (file.size() - pos) / 2 + 1) throw truncated();
    require_memory(static_cast<std::uint64_t>(pixels) * (3 + extra_bytes_per_pixel),
                   "decoding this " + std::to_string(values[0]) + "x" + std::to_string(values[1]) + " image", path);
    rgb.resize(pixels * 3);
    for (std::size_t i = 0; i < samples; ++i) {
      skip_space_and_comments(file, pos);
      if (pos >= file.size()) throw truncated();
      const std::size_t begin = pos;
      unsigned long v = 0;
      for (; pos < file.size() && std::isdigit(static_cast<unsigned char>(file[pos])); ++pos)
        if (v <= 65535) v = v * 10 + static_cast<unsigned long>(file[pos] - '0');  // past 65535: too large, no more
      if (pos == begin || (pos < file.size() && !std::isspace(static_cast<unsigned char>(file[pos])) && file[pos] != '#')) {
        std::size_t end = begin;
        while (end < file.size() && !std::isspace(static_cast<unsigned char>(file[end]))) ++end;
        throw Error(path, line_at(file, begin), "plain PNM sample " + std::to_string(i) + ": expected a whole number, got " +
                                                     quote_token(std::string_view(file).substr(begin, end - begin), 40));
      }
      if (v > maxval)
        throw Error(path, line_at(file, begin), "plain PNM sample " + std::to_string(i) + " is " +
                                                     cap_token(std::string_view(file).substr(begin, pos - begin), 20) +
                                                     ", more than the maxval " + std::to_string(maxval));
      const unsigned char c = scaled(static_cast<unsigned>(v));
      if (channels == 3) rgb[i] = c;
      else rgb[3 * i] = rgb[3 * i + 1] = rgb[3 * i + 2] = c;
    }
  } else {
    const std::size_t data_start = pos + 1;  // one whitespace byte ends the header
    const auto need = pixels * static_cast<std::size_t>(channels * bytes);
    const std::size_t have = file.size() > data_start ? file.size() - data_start : 0;
    if (have < need)
      throw Error(path, 0, "truncated PNM: the header promises " + std::to_string(need) + " bytes of pixels, the file has " +
                               std::to_string(have));
    require_memory(static_cast<std::uint64_t>(pixels) * (3 + extra_bytes_per_pixel),
                   "decoding this " + std::to_string(values[0]) + "x" + std::to_string(values[1]) + " image", path);
    const auto* d = reinterpret_cast<const unsigned char*>(file.data() + data_start);
    rgb.resize(pixels * 3);
    for (std::size_t i = 0; i < pixels; ++i)
      for (long c = 0; c < 3; ++c) {
        const std::size_t sample = i * static_cast<std::size_t>(channels) + static_cast<std::size_t>(channels == 3 ? c : 0);
        const unsigned v = bytes == 2 ? (static_cast<unsigned>(d[2 * sample]) << 8) | d[2 * sample + 1] : d[sample];
        rgb[3 * i + static_cast<std::size_t>(c)] = scaled(v);
      }
  }
  width = static_cast<int>(values[0]);
  height = static_cast<int>(values[1]);
  return true;
}

}  // namespace

std::vector<unsigned char> decode_image_rgb8(const std::string& path, int& width, int& height, std::size_t extra_bytes_per_pixel) {
  return decode_image_bytes_rgb8(read_input_file(path, "image file"), path, width, height, extra_bytes_per_pixel);
}

std::vector<unsigned char> decode_image_bytes_rgb8(const std::string& file, const std::string& path, int& width, int& height,
                                                   std::size_t extra_bytes_per_pixel) {
  if (std::vector<unsigned char> rgb; decode_pnm(path, file, rgb, width, height, extra_bytes_per_pixel)) return rgb;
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
  auto wrapped = [](float t, Wrap w) {
    if (!std::isfinite(t)) return 0.0;
    const double d = static_cast<double>(t);
    if (w == Wrap::clamp) return std::clamp(d, 0.0, 1.0);
    if (w == Wrap::mirror) {
      const double r = d - 2 * std::floor(d / 2);  // [0, 2)
      return r > 1.0 ? 2.0 - r : r;
    }
    const double r = d - std::floor(d);
    return r >= 1.0 ? 0.0 : r;
  };
  const float x = static_cast<float>(wrapped(uv.x, wrap_u_) * width_) - 0.5f;
  const float y = static_cast<float>((1.0 - wrapped(uv.y, wrap_v_)) * height_) - 0.5f;
  const float fx = std::floor(x), fy = std::floor(y);
  if (wrap_u_ != Wrap::repeat || wrap_v_ != Wrap::repeat) {
    // Clamped and mirrored: a footprint past an edge reads the edge's texel (x, y in [-0.5, n - 0.5]).
    const long ix = static_cast<long>(fx), iy = static_cast<long>(fy);
    auto edge = [](long i, int n, Wrap w) {
      if (w == Wrap::repeat) return static_cast<int>(i < 0 ? n - 1 : i >= n ? 0 : i);
      return static_cast<int>(std::clamp(i, 0L, static_cast<long>(n - 1)));
    };
    return {edge(ix, width_, wrap_u_), edge(ix + 1, width_, wrap_u_), edge(iy, height_, wrap_v_), edge(iy + 1, height_, wrap_v_), x - fx, y - fy};
  }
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
