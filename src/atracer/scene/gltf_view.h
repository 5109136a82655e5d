#pragma once
/// \file A glTF 2.0 file's camera and light (issue 45): a perspective camera
/// (its yfov; the node looks down its -z with +y up), animated with its node
/// frame by frame, and a KHR_lights_punctual point light. Without either
/// the scene keeps atracer's automatic camera or light.
#include <cstddef>
#include <string>
#include <vector>

#include "atracer/scene/gltf_accessors.h"
#include "atracer/scene/gltf_animation.h"
#include "atracer/scene/scene.h"

namespace tinygltf {
class Model;
}

namespace atracer::gltf {

/// Gives `scene` the camera `which` names (an index into the file's cameras,
/// or a camera's or its node's name; empty: the first perspective camera in
/// node order), placed by its node at each of `frames` frames (time k / fps),
/// and the first point light in node order (frame 0's place; spot lights
/// as point lights). `in_scene`: the nodes of the scene's tree. Throws Error
/// naming the JSON path, or where `which` names no camera.
void read_camera_and_light(const tinygltf::Model& model, const Accessors& acc, const NodeAnimation& animation, const std::vector<bool>& in_scene,
                           std::size_t frames, double fps, const std::string& which, Scene& scene);

}  // namespace atracer::gltf
