#include "atracer/scene/gltf_view.h"

#include <tiny_gltf.h>

#include <algorithm>
#include <cmath>
#include <numbers>

#include "atracer/util/error.h"
#include "atracer/util/parse.h"

namespace atracer::gltf {
namespace {

Camera camera_of(const Affine& world, float yfov) {
  Camera c;
  c.eye = world.point({0, 0, 0});
  const Vec3 forward = world.vector({0, 0, -1});
  const float l = length(forward);
  c.look_at = c.eye + (l > 0 ? forward / l : Vec3{0, 0, -1});
  c.up = world.vector({0, 1, 0});
  c.fov_y = yfov * 180.0f / std::numbers::pi_v<float>;
  return c;
}

/// The light index a node's KHR_lights_punctual extension names, -1 for
/// none, or -2 for one that is not a whole number below 2^31 (checked before
/// any conversion: 1e300 as an int is undefined).
int light_of(const tinygltf::Node& n) {
  const auto it = n.extensions.find("KHR_lights_punctual");
  if (it == n.extensions.end() || !it->second.IsObject() || !it->second.Has("light")) return -1;
  const tinygltf::Value& v = it->second.Get("light");
  if (!v.IsNumber() && !v.IsInt()) return -2;
  const double d = v.GetNumberAsDouble();
  return d >= 0 && d < 2147483647.0 && d == std::floor(d) ? static_cast<int>(d) : -2;
}

/// A finite double that fits a float, else -1 (the callers refuse negatives).
float checked(double d) { return std::isfinite(d) && std::fabs(d) <= 3e38 ? static_cast<float>(d) : -1.0f; }

}  // namespace

void read_camera_and_light(const tinygltf::Model& model, const Accessors& acc, const NodeAnimation& animation, const std::vector<bool>& in_scene,
                           std::size_t frames, double fps, const std::string& which, Scene& scene) {
  // The camera's node: the first in node order whose camera `which` names.
  int node = -1;
  std::size_t orthographic = 0;
  for (std::size_t i = 0; i < model.nodes.size() && node < 0; ++i) {
    const int c = model.nodes[i].camera;
    if (c < 0 || !in_scene[i]) continue;
    if (static_cast<std::size_t>(c) >= model.cameras.size())
      acc.fail("nodes[" + std::to_string(i) + "].camera", "camera " + std::to_string(c) + " does not exist");
    const tinygltf::Camera& cam = model.cameras[static_cast<std::size_t>(c)];
    const bool named = which.empty() || which == std::to_string(c) || which == cam.name || which == model.nodes[i].name;
    if (!named) continue;
    if (cam.type != "perspective") {
      ++orthographic;
      continue;
    }
    node = static_cast<int>(i);
  }
  if (node < 0 && !which.empty())
    throw Error(acc.file(), 0, "no perspective camera " + quote_token(which) + " is placed in its scene (it has " + std::to_string(model.cameras.size()) +
                                   " cameras; --camera takes a camera's index or name, or its node's name)");
  if (orthographic) scene.warnings.push_back(acc.file() + ": " + std::to_string(orthographic) + " orthographic cameras skipped");
  if (node >= 0) {
    const int c = model.nodes[static_cast<std::size_t>(node)].camera;
    const double yfov = model.cameras[static_cast<std::size_t>(c)].perspective.yfov;
    if (!(yfov > 0) || !(yfov < std::numbers::pi))
      acc.fail("cameras[" + std::to_string(c) + "].perspective.yfov", "must be in (0, pi) radians, not " + std::to_string(yfov));
    const std::string where = acc.file() + ": nodes[" + std::to_string(node) + "]'s camera";
    const std::size_t n = animation.world_moves(static_cast<std::size_t>(node)) ? frames : 1;
    for (std::size_t f = 0; f < n; ++f) {  // the camera's chain of nodes alone, at each frame
      const Camera cam = camera_of(animation.world_at(static_cast<std::size_t>(node), static_cast<float>(static_cast<double>(f) / fps)),
                                   static_cast<float>(yfov));
      validate_camera(cam, where + " at frame " + std::to_string(f));
      if (n > 1) scene.frame_cameras.push_back(cam);
      if (f == 0) scene.camera = cam;
    }
    scene.has_camera = true;
    scene.camera_given = true;
  }
  // The first point (or spot) light in node order, where it stands at frame 0.
  std::size_t skipped = 0;
  for (std::size_t i = 0; i < model.nodes.size(); ++i) {
    const int l = light_of(model.nodes[i]);
    if (l == -1 || !in_scene[i]) continue;
    const std::string lat = "nodes[" + std::to_string(i) + "].extensions.KHR_lights_punctual.light";
    if (l < 0) acc.fail(lat, "is not a light's index (a whole number)");
    if (static_cast<std::size_t>(l) >= model.lights.size()) acc.fail(lat, "light " + std::to_string(l) + " does not exist");
    const tinygltf::Light& g = model.lights[static_cast<std::size_t>(l)];
    if (scene.has_light || (g.type != "point" && g.type != "spot")) {
      ++skipped;
      continue;
    }
    const std::string at = "extensions.KHR_lights_punctual.lights[" + std::to_string(l) + "]";
    PointLight p;
    if (g.color.size() == 3) p.color = {checked(g.color[0]), checked(g.color[1]), checked(g.color[2])};
    p.intensity = checked(g.intensity);
    // As the catalog's lights: colour x intensity x 1e6 finite, so that no pixel sums to inf.
    const float brightest = std::max({p.color.x, p.color.y, p.color.z}) * p.intensity;
    if (!(p.intensity >= 0) || !(p.color.x >= 0 && p.color.y >= 0 && p.color.z >= 0) || !std::isfinite(brightest * 1e6f))
      acc.fail(at, "its colour and intensity must be finite and not negative, and their product not too large to render");
    p.falloff = true;  // glTF lights are in candela, falling off with 1/d^2
    p.position = animation.world_at(i, 0).point({0, 0, 0});
    if (!std::isfinite(p.position.x + p.position.y + p.position.z) || std::fabs(p.position.x) > kMaxRayCoordinate ||
        std::fabs(p.position.y) > kMaxRayCoordinate || std::fabs(p.position.z) > kMaxRayCoordinate)
      acc.fail("nodes[" + std::to_string(i) + "]", "its light stands beyond the coordinate range (README, \"Coordinate range\")");
    scene.light = p;
    scene.has_light = true;
  }
  if (skipped) scene.warnings.push_back(acc.file() + ": " + std::to_string(skipped) + " lights skipped (one point light is used; directional lights are not)");
}

}  // namespace atracer::gltf
