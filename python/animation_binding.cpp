// atracer.Animation: a scene's animation and one structure updated frame by
// frame with the render command's rules (atracer::Animation, StructureUpdater).
#include <mutex>
#include <shared_mutex>

#include "module_args.h"

namespace atracer::pyargs {
namespace {

/// The object: the animation and the lock that keeps update (which rebuilds
/// or refits) apart from queries other Python threads may run meanwhile.
struct PyAnimation {
  explicit PyAnimation(Animation a) : anim(std::move(a)) {}
  Animation anim;
  mutable std::shared_mutex mutex;
};
using Shared = std::shared_lock<std::shared_mutex>;
using Unique = std::unique_lock<std::shared_mutex>;

/// rebuild="auto" or a number N (-fpb): the text RebuildPolicy::parse reads.
std::string rebuild_arg(py::handle obj) {
  if (py::isinstance<py::str>(obj)) {
    std::string s = obj.cast<std::string>();
    if (s != "auto") throw py::value_error("rebuild must be \"auto\" or a number of frames, got " + quote_token(s));
    return s;
  }
  return std::to_string(int_arg(obj, "rebuild", 1, 1 << 30));
}

/// frames=None, "A:B" or (A, B): zero-based and inclusive, as --frames.
std::string frames_arg(py::handle obj) {
  if (obj.is_none()) return "";
  if (py::isinstance<py::str>(obj)) return no_nul(obj.cast<std::string>(), "frames");
  if (py::isinstance<py::tuple>(obj) && py::len(obj) == 2) {
    const auto t = py::reinterpret_borrow<py::tuple>(obj);
    return std::to_string(int_arg(t[0], "frames[0]", 0, std::numeric_limits<std::int32_t>::max())) + ":" +
           std::to_string(int_arg(t[1], "frames[1]", 0, std::numeric_limits<std::int32_t>::max()));
  }
  throw py::value_error("frames must be None, \"A:B\" or a pair (A, B), got " + py::repr(obj).cast<std::string>());
}

}  // namespace

void bind_animation(py::module_& m) {
  py::class_<PyAnimation>(m, "Animation",
                          "A scene's animation and one structure brought to each frame by a build or a refit, with "
                          "the render command's rules: update(frame) builds at the first frame, after a gap, a step "
                          "back or a wrap, every N frames (rebuild=N) or, with rebuild=\"auto\", by `rule`: \"cost\" "
                          "(the default: once the extra render time of the refitted trees since the last build, as "
                          "render() measures it, reaches that build's time; by the threshold until a frame is "
                          "rendered) or \"threshold\" (when the SAH cost passes threshold times the last build's), "
                          "and refits otherwise.")
      .def(py::init([](py::handle scene, py::handle structure, py::handle rebuild, py::handle threshold,
                       py::handle frames, py::handle animate, py::handle scene_root, py::handle threads, py::handle rule,
                       py::handle flatten, py::handle quality) {
             const std::string s = path_arg(scene, "scene"), name = structure_arg(structure);
             const std::string r = rebuild_arg(rebuild), f = frames_arg(frames);
             const std::string a = animate.is_none() ? "" : str_arg(animate, "animate");
             const double th = py::cast<double>(threshold);
             BuildConfig config;
             config.threads = threads_arg(threads);
             config.quality = quality_arg(quality);
             const std::string root = path_arg(scene_root, "scene_root"), how = str_arg(rule, "rule");
             const bool flat = bool_arg(flatten, "flatten");
             const py::gil_scoped_release release;
             return std::make_unique<PyAnimation>(Animation(s, name, r, th, f, a, root, config, how, flat));
           }),
           py::arg("scene"), py::arg("structure") = "bvh8", py::arg("rebuild") = "auto", py::arg("threshold") = 1.3,
           py::arg("frames") = py::none(), py::arg("animate") = py::none(), py::arg("scene_root") = "",
           py::arg("threads") = 0, py::arg("rule") = "cost", py::arg("flatten") = false, py::arg("quality") = "auto",
           "scene: a catalog name or a path. rebuild: \"auto\" or a number N (-fpb). frames: None, \"A:B\" or (A, B). "
           "animate: None or the command line's KIND[:N[:SEED]] (\"deform\"). threads: 0 for every core. "
           "rule: \"cost\" or \"threshold\" (--rebuild-rule). flatten: trace one triangle soup (--flatten) instead of "
           "two levels where the scene knows its instances (the marbles). quality: as --quality (\"auto\": a "
           "two-level scene's static meshes with spatial splits, everything rebuilt or refitted with object splits).")
      .def_property_readonly("frame_count", [](const PyAnimation& p) { return p.anim.frame_count(); })
      .def_property_readonly("structure", [](const PyAnimation& p) { return p.anim.structure_name(); })
      .def_property_readonly("frame", [](const PyAnimation& p) -> py::object {
        const Shared lock(p.mutex);
        return p.anim.has_frame() ? py::object(py::int_(p.anim.current_frame())) : py::object(py::none());
      })
      .def(
          "update",
          [](PyAnimation& p, py::handle frame) {
            const auto f = static_cast<std::size_t>(int_arg(frame, "frame", 0, std::numeric_limits<std::int32_t>::max()));
            UpdateInfo u;
            {
              const py::gil_scoped_release release;
              const Unique lock(p.mutex);
              u = p.anim.update(f);
            }
            py::dict d;
            d["frame"] = u.frame;
            d["rebuilt"] = u.rebuilt;
            d["reason"] = u.reason;
            d["sah_cost"] = u.sah_cost;
            d["update_ms"] = u.update_ms;
            return d;
          },
          py::arg("frame"),
          "Loads the frame and builds or refits: a dict of rebuilt, reason (the stats column rebuild_reason), "
          "sah_cost and update_ms.")
      .def(
          "intersect",
          [](const PyAnimation& p, py::handle origins, py::handle directions, py::handle tmin, py::handle tmax) {
            std::vector<Ray> rays = make_rays(origins, directions, tmin, tmax);
            std::vector<Hit> hits(rays.size());
            py::array_t<std::int64_t> instance(static_cast<py::ssize_t>(hits.size()));
            std::int64_t* ip = instance.mutable_data();
            {
              const py::gil_scoped_release release;
              const Shared lock(p.mutex);
              p.anim.intersect(rays, hits);
              for (std::size_t i = 0; i < hits.size(); ++i) {
                const std::uint32_t k = p.anim.instance_of(hits[i].prim);
                ip[i] = k == kInvalidId ? -1 : static_cast<std::int64_t>(k);
              }
            }
            py::dict d = hits_dict(hits);
            d["instance"] = instance;
            return d;
          },
          py::arg("origins"), py::arg("directions"), py::arg("tmin") = 0.0f,
          py::arg("tmax") = std::numeric_limits<float>::infinity(),
          "Closest hits on the current frame, as Structure.intersect, plus instance: the instance each hit "
          "belongs to (-1 for a miss, and where the animation traces one soup).")
      .def_property_readonly("two_level", [](const PyAnimation& p) { return p.anim.two_level(); },
                             "Whether the structure has two levels (the scene's instances, not flattened).")
      .def(
          "occluded",
          [](const PyAnimation& p, py::handle origins, py::handle directions, py::handle tmin, py::handle tmax) {
            const std::vector<Ray> rays = make_rays(origins, directions, tmin, tmax);
            py::array_t<bool> out(static_cast<py::ssize_t>(rays.size()));
            {
              const py::gil_scoped_release release;
              const Shared lock(p.mutex);
              p.anim.occluded(rays, std::span<std::uint8_t>(reinterpret_cast<std::uint8_t*>(out.mutable_data()), rays.size()));
            }
            return out;
          },
          py::arg("origins"), py::arg("directions"), py::arg("tmin") = 0.0f,
          py::arg("tmax") = std::numeric_limits<float>::infinity(), "Any hit on the current frame, as Structure.occluded.")
      .def(
          "render",
          [](const PyAnimation& p, py::handle width, py::handle height, py::handle mode, py::handle spp, py::handle threads) {
            const auto w = static_cast<unsigned>(int_arg(width, "width", 1, 16384));
            const auto h = static_cast<unsigned>(int_arg(height, "height", 1, 16384));
            const std::string md = str_arg(mode, "mode");
            const auto n = static_cast<unsigned>(int_arg(spp, "spp", 1, 1 << 20));
            const unsigned th = threads_arg(threads);
            std::vector<Vec3> linear;
            {
              const py::gil_scoped_release release;
              const Shared lock(p.mutex);
              linear = p.anim.render(w, h, md, n, th);
            }
            py::array_t<float> out({static_cast<py::ssize_t>(h), static_cast<py::ssize_t>(w), py::ssize_t{3}});
            std::memcpy(out.mutable_data(), linear.data(), linear.size() * sizeof(Vec3));
            return out;
          },
          py::arg("width") = 512, py::arg("height") = 512, py::arg("mode") = "raycast", py::arg("spp") = 1,
          py::arg("threads") = 0,
          "The current frame with the scene's camera through the structure it has (no new build): (H,W,3) float32 "
          "linear radiance.")
      .def("__repr__", [](const PyAnimation& p) {
        return "<atracer.Animation '" + p.anim.structure_name() + "', " + std::to_string(p.anim.frame_count()) + " frames>";
      });
}

}  // namespace atracer::pyargs
