#include "atracer/scene/gltf_material.h"

#include <tiny_gltf.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <tuple>

#include "atracer/scene/texture.h"
#include "atracer/util/error.h"

namespace atracer::gltf {
namespace {

Texture::Wrap wrap_of(int mode, const Accessors& acc, const std::string& at) {
  switch (mode) {
    case TINYGLTF_TEXTURE_WRAP_REPEAT: return Texture::Wrap::repeat;
    case TINYGLTF_TEXTURE_WRAP_CLAMP_TO_EDGE: return Texture::Wrap::clamp;
    case TINYGLTF_TEXTURE_WRAP_MIRRORED_REPEAT: return Texture::Wrap::mirror;
    default: acc.fail(at, "unknown wrap mode " + std::to_string(mode));
  }
}

/// Texture `index` decoded, its texels times `factor`.
std::shared_ptr<const Texture> texture(const tinygltf::Model& model, const Accessors& acc, const std::map<int, std::string>& uri_images, int index,
                                       Vec3 factor, const std::string& at) {
  if (index < 0 || static_cast<std::size_t>(index) >= model.textures.size()) acc.fail(at + ".index", "texture " + std::to_string(index) + " does not exist");
  const tinygltf::Texture& t = model.textures[static_cast<std::size_t>(index)];
  const std::string tat = "textures[" + std::to_string(index) + "]";
  if (t.source < 0 || static_cast<std::size_t>(t.source) >= model.images.size())
    acc.fail(tat + ".source", "image " + std::to_string(t.source) + " does not exist");
  const tinygltf::Image& image = model.images[static_cast<std::size_t>(t.source)];
  const std::string iat = "images[" + std::to_string(t.source) + "]";
  std::string bytes;
  if (image.bufferView >= 0) {
    const std::span<const unsigned char> b = acc.view_bytes(image.bufferView, iat + ".bufferView");
    bytes.assign(reinterpret_cast<const char*>(b.data()), b.size());
  } else if (const auto it = uri_images.find(t.source); it != uri_images.end()) {
    bytes = it->second;
  } else {
    acc.fail(iat + ".uri", "image '" + image.uri.substr(0, 80) + "' could not be read (missing, or outside the file's folder)");
  }
  int w = 0, h = 0;
  std::vector<unsigned char> rgb = decode_image_bytes_rgb8(bytes, acc.file() + ": " + iat, w, h, sizeof(std::uint32_t));
  if (factor.x != 1 || factor.y != 1 || factor.z != 1)
    for (std::size_t i = 0; i < rgb.size(); ++i) {
      const float f = i % 3 == 0 ? factor.x : i % 3 == 1 ? factor.y : factor.z;
      rgb[i] = static_cast<unsigned char>(std::lround(std::clamp(static_cast<float>(rgb[i]) * f, 0.0f, 255.0f)));
    }
  auto tex = std::make_shared<Texture>(w, h, rgb);
  if (t.sampler >= 0) {
    if (static_cast<std::size_t>(t.sampler) >= model.samplers.size()) acc.fail(tat + ".sampler", "sampler " + std::to_string(t.sampler) + " does not exist");
    const tinygltf::Sampler& s = model.samplers[static_cast<std::size_t>(t.sampler)];
    const std::string sat = "samplers[" + std::to_string(t.sampler) + "]";
    tex->set_wrap(wrap_of(s.wrapS, acc, sat + ".wrapS"), wrap_of(s.wrapT, acc, sat + ".wrapT"));
  }
  return tex;
}

}  // namespace

void read_materials(const tinygltf::Model& model, const Accessors& acc, const std::map<int, std::string>& uri_images, Scene& scene) {
  scene.materials.emplace_back();
  // One decoded texture a texture and factor, however many materials use it.
  std::map<std::tuple<int, float, float, float>, std::shared_ptr<const Texture>> decoded;
  std::size_t other_sets = 0;
  for (std::size_t k = 0; k < model.materials.size(); ++k) {
    const tinygltf::Material& g = model.materials[k];
    const std::string at = "materials[" + std::to_string(k) + "]";
    Material m;
    m.name = g.name.empty() ? at : g.name;
    // Factors are in [0, 1] (the spec's range; checked before any conversion to float).
    auto factors = [&](const std::vector<double>& v, const std::string& key) {
      for (double d : v)
        if (!(d >= 0 && d <= 1)) acc.fail(at + "." + key, "its factors must lie in [0, 1]");
    };
    const std::vector<double>& c = g.pbrMetallicRoughness.baseColorFactor;
    factors(c, "pbrMetallicRoughness.baseColorFactor");
    factors(g.emissiveFactor, "emissiveFactor");
    if (c.size() >= 3) m.diffuse = {static_cast<float>(c[0]), static_cast<float>(c[1]), static_cast<float>(c[2])};
    if (g.emissiveFactor.size() == 3)
      m.emission = {static_cast<float>(g.emissiveFactor[0]), static_cast<float>(g.emissiveFactor[1]), static_cast<float>(g.emissiveFactor[2])};
    const tinygltf::TextureInfo& base = g.pbrMetallicRoughness.baseColorTexture;
    if (base.index >= 0) {
      other_sets += base.texCoord != 0;
      std::shared_ptr<const Texture>& t = decoded[{base.index, m.diffuse.x, m.diffuse.y, m.diffuse.z}];
      if (!t) t = texture(model, acc, uri_images, base.index, m.diffuse, at + ".pbrMetallicRoughness.baseColorTexture");
      m.diffuse_map = t;
    }
    scene.materials.push_back(m);
  }
  if (other_sets)
    scene.warnings.push_back(acc.file() + ": " + std::to_string(other_sets) + " base colour textures name TEXCOORD_1 or later (TEXCOORD_0 is used)");
}

}  // namespace atracer::gltf
