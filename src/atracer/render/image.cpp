#include "atracer/render/image.h"

#include <cstdio>
#include <filesystem>
#include <memory>

#include "atracer/util/error.h"
#include "stb_image.h"
#include "stb_image_write.h"
#ifdef ATRACER_HAVE_EXR
#include <tinyexr.h>
#endif
#include <cstdlib>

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

#ifdef ATRACER_HAVE_EXR
bool exr_available() { return true; }

void write_exr(const std::string& path, unsigned width, unsigned height, const std::vector<Vec3>& linear) {
  if (linear.size() != static_cast<std::size_t>(width) * height) throw Error(path, 0, "EXR: pixel count does not match the size");
  const std::string tmp = path + ".tmp";
  const char* err = nullptr;
  if (SaveEXR(&linear[0].x, static_cast<int>(width), static_cast<int>(height), 3, 0, tmp.c_str(), &err) < 0) {
    const std::string msg = err ? err : "unknown error";
    if (err) FreeEXRErrorMessage(err);
    std::remove(tmp.c_str());
    throw Error(path, 0, "cannot write EXR: " + msg);
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) { std::remove(tmp.c_str()); throw Error(path, 0, "cannot move the finished EXR into place: " + ec.message()); }
}

std::vector<Vec3> read_exr(const std::string& path, unsigned& width, unsigned& height) {
  float* rgba = nullptr;
  int w = 0, h = 0;
  const char* err = nullptr;
  if (LoadEXR(&rgba, &w, &h, path.c_str(), &err) < 0) {
    const std::string msg = err ? err : "unknown error";
    if (err) FreeEXRErrorMessage(err);
    throw Error(path, 0, "cannot read EXR: " + msg);
  }
  std::vector<Vec3> out(static_cast<std::size_t>(w) * h);
  for (std::size_t i = 0; i < out.size(); ++i) out[i] = {rgba[4 * i], rgba[4 * i + 1], rgba[4 * i + 2]};
  std::free(rgba);
  width = static_cast<unsigned>(w);
  height = static_cast<unsigned>(h);
  return out;
}
#else
bool exr_available() { return false; }
void write_exr(const std::string& path, unsigned, unsigned, const std::vector<Vec3>&) {
  throw Error(path, 0, "EXR output is unavailable: this build has no tinyexr (install libtinyexr-dev and rebuild)");
}
std::vector<Vec3> read_exr(const std::string& path, unsigned&, unsigned&) {
  throw Error(path, 0, "EXR input is unavailable: this build has no tinyexr");
}
#endif

Image read_image(const std::string& path) {
  int w = 0, h = 0, n = 0;
  std::unique_ptr<unsigned char, void (*)(void*)> data(stbi_load(path.c_str(), &w, &h, &n, 3), stbi_image_free);
  if (!data) throw Error(path, 0, std::string("cannot read image: ") + stbi_failure_reason());
  Image img(static_cast<unsigned>(w), static_cast<unsigned>(h));
  std::copy(data.get(), data.get() + img.rgb.size(), img.rgb.begin());
  return img;
}

}  // namespace atracer
