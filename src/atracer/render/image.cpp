#include "atracer/render/image.h"

#include <cstdio>
#include <filesystem>
#include <memory>

#include "atracer/util/error.h"
#include "stb_image.h"
#include "stb_image_write.h"

namespace atracer {

void write_png(const std::string& path, const Image& image) {
  const std::string tmp = path + ".tmp";
  const int stride = static_cast<int>(image.width * 3);
  if (!stbi_write_png(tmp.c_str(), static_cast<int>(image.width), static_cast<int>(image.height), 3,
                      image.rgb.data(), stride)) {
    std::remove(tmp.c_str());
    throw Error(path, 0, "cannot write PNG");
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::remove(tmp.c_str());
    throw Error(path, 0, "cannot move the finished PNG into place: " + ec.message());
  }
}

Image read_image(const std::string& path) {
  int w = 0, h = 0, n = 0;
  std::unique_ptr<unsigned char, void (*)(void*)> data(stbi_load(path.c_str(), &w, &h, &n, 3), stbi_image_free);
  if (!data) throw Error(path, 0, std::string("cannot read image: ") + stbi_failure_reason());
  Image img(static_cast<unsigned>(w), static_cast<unsigned>(h));
  std::copy(data.get(), data.get() + img.rgb.size(), img.rgb.begin());
  return img;
}

}  // namespace atracer
