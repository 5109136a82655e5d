#include "atracer/scene/texture.h"

#include <cmath>
#include <memory>

#include "atracer/util/error.h"
#include "stb_image.h"

namespace atracer {

Texture::Texture(int width, int height, std::vector<Vec3> texels)
    : width_(width), height_(height), texels_(std::move(texels)) {
  if (width <= 0 || height <= 0 || texels_.size() != static_cast<std::size_t>(width) * height)
    throw Error("texture: size does not match its texel count");
}

Texture Texture::load(const std::string& path) {
  int w = 0, h = 0, n = 0;
  std::unique_ptr<unsigned char, void (*)(void*)> data(stbi_load(path.c_str(), &w, &h, &n, 3), stbi_image_free);
  if (!data) throw Error(path, 0, std::string("cannot read image: ") + stbi_failure_reason());
  std::vector<Vec3> texels(static_cast<std::size_t>(w) * h);
  for (std::size_t i = 0; i < texels.size(); ++i)
    texels[i] = Vec3{static_cast<float>(data.get()[3 * i]), static_cast<float>(data.get()[3 * i + 1]),
                      static_cast<float>(data.get()[3 * i + 2])} * (1.0f / 255.0f);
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
