#pragma once
/// \file Textures: RGB images sampled with bilinear filtering and wrapping.
#include <cstdint>
#include <string>
#include <vector>

#include "atracer/core/vec.h"

namespace atracer {

/// Reads an image file (any format stb_image reads, and plain PPM/PGM: P3/P2) as 8-bit RGB, row 0 at the
/// top. Only regular files; the decoded size (plus extra_bytes_per_pixel the
/// caller will allocate) is checked against available memory before decoding.
/// Throws Error naming the file.
std::vector<unsigned char> decode_image_rgb8(const std::string& path, int& width, int& height,
                                             std::size_t extra_bytes_per_pixel = 0);
/// The same from an image's bytes (a glTF file's embedded image); `name` names it in errors.
std::vector<unsigned char> decode_image_bytes_rgb8(const std::string& bytes, const std::string& name, int& width, int& height,
                                                   std::size_t extra_bytes_per_pixel = 0);

class Texture {
 public:
  /// How a coordinate outside [0, 1] reads (glTF's sampler wrap modes; OBJ's is repeat).
  enum class Wrap : std::uint8_t { repeat, clamp, mirror };
  /// rgb: width x height texels of 8-bit R, G, B, row 0 at the top (stb_image's order).
  Texture(int width, int height, const std::vector<unsigned char>& rgb);
  /// Loads any format stb_image reads (PNG, JPEG, PPM, TGA, BMP ...) and plain (ASCII) PPM/PGM;
  /// throws Error naming the file (and the line, in a plain PNM's text).
  static Texture load(const std::string& path);

  int width() const { return width_; }
  int height() const { return height_; }
  /// Texel (x, y) in [0, 1]: each 8-bit channel c as c * (1 / 255).
  Vec3 texel(int x, int y) const {
    const std::uint32_t t = texels_[static_cast<std::size_t>(y) * width_ + x];
    return Vec3{static_cast<float>(t & 0xffu), static_cast<float>((t >> 8) & 0xffu), static_cast<float>(t >> 16)} *
           (1.0f / 255.0f);
  }
  /// How u and v wrap (default repeat).
  void set_wrap(Wrap u, Wrap v) { wrap_u_ = u, wrap_v_ = v; }
  /// Bilinear lookup, wrapping as set_wrap says; uv (0,0) is the bottom-left corner (OBJ convention).
  Vec3 sample(Vec2 uv) const;
  /// Starts loading the texels sample(uv) reads (a hint; changes nothing).
  void prefetch(Vec2 uv) const;

 private:
  /// The four texels around uv (columns x0, x1, rows y0, y1) and the bilinear weights.
  struct Footprint { int x0, x1, y0, y1; float ax, ay; };
  Footprint footprint(Vec2 uv) const;
  int width_, height_;
  Wrap wrap_u_ = Wrap::repeat, wrap_v_ = Wrap::repeat;
  /// Row 0 is the top of the image; R | G << 8 | B << 16. Four bytes a texel,
  /// not a Vec3's twelve: a lookup's four texels miss the cache a third as
  /// often (the BART kitchen's floor is 3.3 MB as 8-bit RGB, 13 MB as floats;
  /// texture lookups were 14% of a raycast kitchen frame with bvh8).
  std::vector<std::uint32_t> texels_;
};

}  // namespace atracer
