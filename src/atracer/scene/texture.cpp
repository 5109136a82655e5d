#include "atracer/scene/texture.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <memory>

#include "atracer/util/error.h"
#include "stb_image.h"

namespace atracer {

Texture::Texture(int width, int height, std::vector<Vec3> texels)
    : width_(width), height_(height), texels_(std::move(texels)) {
  if (width <= 0 || height <= 0 || texels_.size() != static_cast<std::size_t>(width) * height)
    throw Error("texture: size does not match its texel count");
}

namespace {

/// Debian's stb_image accepts a binary PPM/PGM whose pixel data is cut short
/// and returns garbage: check the size against the header first.
void check_binary_pnm(const std::string& path) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) throw Error(path, 0, "cannot open file");
  char magic[2] = {0, 0};
  const bool pnm = std::fread(magic, 1, 2, f) == 2 && magic[0] == 'P' && (magic[1] == '5' || magic[1] == '6');
  long values[3] = {0, 0, 0};
  bool ok = true;
  for (int k = 0; pnm && k < 3 && ok; ++k) {
    int c = std::fgetc(f);
    for (;;) {  // whitespace and comments
      while (c != EOF && std::isspace(c)) c = std::fgetc(f);
      if (c != '#') break;
      while (c != EOF && c != '\n') c = std::fgetc(f);
    }
    if (c == EOF || !std::isdigit(c)) { ok = false; break; }
    while (c != EOF && std::isdigit(c)) { values[k] = values[k] * 10 + (c - '0'); if (values[k] > 1000000) ok = false; c = std::fgetc(f); }
  }
  const long data_start = std::ftell(f);
  std::fseek(f, 0, SEEK_END);
  const long size = std::ftell(f);
  std::fclose(f);
  if (!pnm) return;
  if (!ok) throw Error(path, 0, "bad PNM header");
  const long channels = magic[1] == '6' ? 3 : 1, bytes = values[2] > 255 ? 2 : 1;
  const long need = values[0] * values[1] * channels * bytes;
  if (size - data_start < need)
    throw Error(path, 0, "truncated PNM: the header promises " + std::to_string(need) + " bytes of pixels, the file has " +
                             std::to_string(std::max(0L, size - data_start)));
}

}  // namespace

Texture Texture::load(const std::string& path) {
  check_binary_pnm(path);
  int w = 0, h = 0, n = 0;
  std::unique_ptr<unsigned char, void (*)(void*)> data(stbi_load(path.c_str(), &w, &h, &n, 3), stbi_image_free);
  if (!data) throw Error(path, 0, std::string("cannot read image: ") + stbi_failure_reason());
  std::vector<Vec3> texels(static_cast<std::size_t>(w) * h);
  const unsigned char* px = data.get();
  for (std::size_t i = 0; i < texels.size(); ++i) {
    const Vec3 c{static_cast<float>(px[3 * i]), static_cast<float>(px[3 * i + 1]), static_cast<float>(px[3 * i + 2])};
    texels[i] = c * (1.0f / 255.0f);
  }
  return Texture(w, h, std::move(texels));
}

Vec3 Texture::sample(Vec2 uv) const {
  // Texel centres sit at half-integer coordinates; v = 0 is the bottom row.
  const float x = uv.x * static_cast<float>(width_) - 0.5f;
  const float y = (1.0f - uv.y) * static_cast<float>(height_) - 0.5f;
  const float fx = std::floor(x), fy = std::floor(y);
  const float ax = x - fx, ay = y - fy;
  auto wrap = [](long i, int n) { long m = i % n; return static_cast<int>(m < 0 ? m + n : m); };
  const long ix = static_cast<long>(fx), iy = static_cast<long>(fy);
  const int x0 = wrap(ix, width_), x1 = wrap(ix + 1, width_);
  const int y0 = wrap(iy, height_), y1 = wrap(iy + 1, height_);
  return (texel(x0, y0) * (1 - ax) + texel(x1, y0) * ax) * (1 - ay) +
         (texel(x0, y1) * (1 - ax) + texel(x1, y1) * ax) * ay;
}

}  // namespace atracer
