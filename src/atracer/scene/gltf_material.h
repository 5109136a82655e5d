#pragma once
/// \file A glTF 2.0 file's materials (issue 45): baseColorFactor, and its
/// baseColorTexture (decoded through stb_image, the factor multiplied in,
/// with its sampler's wrap modes: REPEAT, CLAMP_TO_EDGE, MIRRORED_REPEAT),
/// and emissiveFactor for the path tracer. Material 0 is the default;
/// glTF material k is k + 1.
#include <map>
#include <string>

#include "atracer/scene/gltf_accessors.h"
#include "atracer/scene/scene.h"

namespace tinygltf {
class Model;
}

namespace atracer::gltf {

/// Appends the default and the file's materials to scene.materials.
/// `uri_images`: the bytes of each image given by a URI (a data: URI or an
/// external file), as tinygltf read them; images in a buffer view are read
/// from it. Throws Error naming the JSON path (an image that is missing or
/// cannot be decoded, a texture or sampler that does not exist).
void read_materials(const tinygltf::Model& model, const Accessors& acc, const std::map<int, std::string>& uri_images, Scene& scene);

}  // namespace atracer::gltf
