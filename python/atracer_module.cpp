// The Python extension atracer._atracer (pybind11): the public C++ API
// (atracer/atracer.h) over NumPy arrays, plus the renderer. Arguments are
// checked here, so a wrong shape, dtype or index is a ValueError with a clear
// message and never reaches the library. Tracing and building release the GIL.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <limits>
#include <mutex>
#include <shared_mutex>
#include <thread>

#include "atracer/accel/accel.h"
#include "atracer/accel/two_level/instanced_accel.h"
#include "atracer/atracer.h"
#include "atracer/render/integrators.h"
#include "atracer/render/renderer.h"
#include "atracer/scene/catalog.h"
#include "atracer/util/parallel.h"
#include "atracer/util/parse.h"
#include "module_args.h"

namespace py = pybind11;

namespace atracer {
namespace {

using namespace pyargs;  // NOLINT(google-build-using-namespace): the module's own helpers

/// The Python object: a Structure and the lock that keeps refit (which
/// rewrites it) apart from the queries that other Python threads may run at
/// the same time, since every method releases the GIL.
struct PyStructure {
  explicit PyStructure(Structure st) : s(std::move(st)) {}
  Structure s;
  mutable std::shared_mutex mutex;
};

/// `self` as a PyStructure. An object made by Structure.__new__ alone has no
/// C++ object yet (pybind11 has not constructed its holder): a ValueError.
PyStructure& self_of(py::handle self) {
  if (!py::isinstance<PyStructure>(self)) throw py::value_error("not an atracer.Structure");
  auto* inst = reinterpret_cast<py::detail::instance*>(self.ptr());
  const py::detail::value_and_holder vh = inst->get_value_and_holder(py::detail::get_type_info(typeid(PyStructure)));
  if (!vh || !vh.holder_constructed())
    throw py::value_error("this atracer.Structure was never built (make one with atracer.Structure(...))");
  return *vh.value_ptr<PyStructure>();
}

py::tuple mesh_arrays(const Mesh& mesh) {
  py::array_t<float> v({static_cast<py::ssize_t>(mesh.vertices.size()), py::ssize_t{3}});
  py::array_t<std::uint32_t> t({static_cast<py::ssize_t>(mesh.triangles.size()), py::ssize_t{3}});
  std::memcpy(v.mutable_data(), mesh.vertices.data(), mesh.vertices.size() * sizeof(Vec3));
  std::memcpy(t.mutable_data(), mesh.triangles.data(), mesh.triangles.size() * sizeof(Index3));
  return py::make_tuple(v, t);
}

py::array_t<float> render_image(const std::string& scene_name, const std::string& structure, unsigned width, unsigned height,
                                const std::string& mode, std::size_t frame, unsigned spp, unsigned threads, bool watertight,
                                const std::string& scene_root) {
  RenderSettings rs;
  rs.width = width;
  rs.height = height;
  rs.spp = spp;
  rs.threads = threads ? threads : std::max(1u, std::thread::hardware_concurrency());
  rs.seed = frame;
  rs.tonemap = default_tonemap(mode);
  std::unique_ptr<Integrator> integrator = make_integrator(mode);
  std::vector<Vec3> linear;
  {
    const py::gil_scoped_release release;
    const Scene scene = load_named_or_path(scene_name, scene_root);
    const FrameData data(scene, frame);  // checks the frame
    BuildConfig config;
    config.watertight = watertight;
    config.threads = rs.threads;
    // The soup where the scene stores one (as ever), else its two levels (a forest).
    auto accel = scene.instancing && scene.instancing->soupless ? make_scene_accel(scene, structure) : make_accel(structure);
    build_structure(*accel, data.view(), config);
    const RenderContext ctx(*accel, scene, data.view(), scene.camera_at(frame));
    linear = render(ctx, *integrator, rs).linear;
  }
  py::array_t<float> out({static_cast<py::ssize_t>(height), static_cast<py::ssize_t>(width), py::ssize_t{3}});
  std::memcpy(out.mutable_data(), linear.data(), linear.size() * sizeof(Vec3));
  return out;
}

}  // namespace
}  // namespace atracer

PYBIND11_MODULE(_atracer, m) {
  using namespace atracer;
  m.doc() = "atracer: ray tracing of triangle meshes (see the package docstring)";
  m.attr("__version__") = version();
  // atracer.Error, a ValueError; its message is decoded leniently (a file's
  // bytes may be quoted in it), and a message is never lost.
  static py::exception<Error> error_type(m, "Error", PyExc_ValueError);
  py::register_exception_translator([](std::exception_ptr p) {  // NOLINT(performance-unnecessary-value-param): pybind11's signature
    auto set_error = [](const std::string& what) {
      PyObject* text = PyUnicode_DecodeUTF8(what.data(), static_cast<Py_ssize_t>(what.size()), "replace");
      PyErr_SetObject(error_type.ptr(), text);
      Py_XDECREF(text);
    };
    try {
      if (p) std::rethrow_exception(p);
    } catch (const ThreadLimitError& e) {  // the library names no argument: here it is `threads`
      set_error(std::string(e.what()) + " (the threads argument)");
    } catch (const Error& e) {
      set_error(e.what());
    }
  });

  m.def("structures", &structures, "The names of every structure compiled in.");

  using Lock = std::shared_lock<std::shared_mutex>;
  py::class_<PyStructure>(m, "Structure", "A built acceleration structure over a triangle mesh (it keeps a copy).")
      .def(py::init([](py::handle name, py::handle vertices, py::handle indices, py::handle bins, py::handle max_leaf,
                       py::handle threads, py::handle watertight, py::handle split, py::handle leaf_layout, py::handle close,
                       py::handle quality) {
             const std::string n = structure_arg(name);
             const BuildConfig config = config_of(bins, max_leaf, threads, watertight, split, leaf_layout, quality);
             const FloatArray v = points(vertices, "vertices");
             const std::vector<Index3> t = triangles(indices, static_cast<std::size_t>(v.shape(0)));
             if (!close.is_none()) {  // motion blur: vertices at the shutter's open, close at its close
               const FloatArray c = points(close, "close");
               const py::gil_scoped_release release;
               return std::make_unique<PyStructure>(Structure::motion_blur(n, as_vec3(v), as_vec3(c), t, config));
             }
             const py::gil_scoped_release release;
             return std::make_unique<PyStructure>(Structure(n, as_vec3(v), t, config));
           }),
           py::arg("name"), py::arg("vertices"), py::arg("indices"), py::arg("bins") = 8, py::arg("max_leaf") = 16,
           py::arg("threads") = 0, py::arg("watertight") = false,
           py::arg("split") = four_way_split_name(BuildConfig{}.split), py::arg("leaf_layout") = "copy", py::arg("close") = py::none(),
           py::arg("quality") = "medium",
           "Builds structure `name` over (N,3) float32 vertices and (M,3) uint32 indices. threads: build and "
           "trace threads (0: every core). watertight: the watertight triangle test. split: the 4-way split "
           "rule of sbih, sbih2, sbih2x8 and sbih2x16 (thesis, optimal, interval, visit, wide or binary, as --split). "
           "close: (N,3) vertices at the shutter's close, for a motion-blur structure (bvh8, brute, embree*): "
           "its rays take times= in [0, 1]. "
           "leaf_layout: copy (triangle copies in SIMD packs) or index (ids only; honoured by bih, kdtree, "
           "sbih, sbih2, sbih2x8 and sbih2x16, as --leaf-layout). quality: medium (binned SAH) or high (bvh, bvh8 "
           "and sbvh: the split BVH, spatial splits for static meshes, as --quality); auto is medium for one mesh.")
      .def_static(
          "load",
          [](py::handle path, py::handle vertices, py::handle indices, py::handle threads) {
            const std::string p = path_arg(path, "path");
            const FloatArray v = points(vertices, "vertices");
            const std::vector<Index3> t = triangles(indices, static_cast<std::size_t>(v.shape(0)));
            const unsigned th = threads_arg(threads);
            const py::gil_scoped_release release;
            return std::make_unique<PyStructure>(Structure::load(p, as_vec3(v), t, th));
          },
          py::arg("path"), py::arg("vertices"), py::arg("indices"), py::arg("threads") = 0,
          "Loads a structure saved with save() (or `atracer build -o`) for these vertices and indices.")
      .def(
          "refit",
          [](py::handle self, py::handle vertices, py::handle close) {
            PyStructure& ps = self_of(self);
            const FloatArray v = points(vertices, "vertices");  // Structure::refit checks the count
            const FloatArray c = close.is_none() ? FloatArray() : points(close, "close");
            const py::gil_scoped_release release;
            const std::unique_lock<std::shared_mutex> lock(ps.mutex);  // no query runs while it changes
            if (close.is_none()) ps.s.refit(as_vec3(v));
            else ps.s.refit(as_vec3(v), as_vec3(c));
          },
          py::arg("vertices"), py::arg("close") = py::none(),
          "New positions for the same triangles (refits in linear time); with close=, a motion-blur structure's "
          "two ends.")
      .def(
          "intersect",
          [](py::handle self, py::handle origins, py::handle directions, py::handle tmin, py::handle tmax, py::handle times) {
            const PyStructure& ps = self_of(self);
            std::vector<Ray> rays = make_rays(origins, directions, tmin, tmax);
            const std::vector<float> t = ray_times(times, rays.size());
            std::vector<Hit> hits(rays.size());
            {
              const py::gil_scoped_release release;
              const Lock lock(ps.mutex);
              if (t.empty()) ps.s.intersect(rays, hits);
              else ps.s.intersect(rays, t, hits);
            }
            return hits_dict(hits);
          },
          py::arg("origins"), py::arg("directions"), py::arg("tmin") = 0.0f,
          py::arg("tmax") = std::numeric_limits<float>::infinity(), py::arg("times") = py::none(),
          "Closest hits of (N,3) origins and directions in (tmin, tmax): a dict of arrays t (inf on a miss), prim "
          "(0xFFFFFFFF on a miss), u and v (barycentrics of vertices 1 and 2). A ray that cannot be traced (tmin < 0, "
          "tmin > tmax, a non-finite value, a coordinate beyond 1e12, a direction whose largest component is below 1e-3) "
          "raises ValueError naming the ray, before any is traced. times: each ray's time in [0, 1] (a number or one "
          "per ray) for a motion-blur structure (built with close=): the triangles at vertices + (close - vertices) t.")
      .def(
          "occluded",
          [](py::handle self, py::handle origins, py::handle directions, py::handle tmin, py::handle tmax, py::handle times) {
            const PyStructure& ps = self_of(self);
            const std::vector<Ray> rays = make_rays(origins, directions, tmin, tmax);
            const std::vector<float> t = ray_times(times, rays.size());
            py::array_t<bool> out(static_cast<py::ssize_t>(rays.size()));
            static_assert(sizeof(bool) == sizeof(std::uint8_t));
            {
              const py::gil_scoped_release release;
              const Lock lock(ps.mutex);
              const std::span<std::uint8_t> o(reinterpret_cast<std::uint8_t*>(out.mutable_data()), rays.size());
              if (t.empty()) ps.s.occluded(rays, o);
              else ps.s.occluded(rays, t, o);
            }
            return out;
          },
          py::arg("origins"), py::arg("directions"), py::arg("tmin") = 0.0f,
          py::arg("tmax") = std::numeric_limits<float>::infinity(), py::arg("times") = py::none(),
          "Whether anything is hit in (tmin, tmax), per ray: a bool array. Rays are checked as intersect's; times as intersect's.")
      .def(
          "save",
          [](py::handle self, py::handle path) {
            const PyStructure& ps = self_of(self);
            const std::string p = path_arg(path, "path");
            const py::gil_scoped_release release;
            const Lock lock(ps.mutex);
            ps.s.save(p);
          },
          py::arg("path"), "Writes the structure to a file (atomically).")
      .def(
          "memory",
          [](py::handle self) {
            const PyStructure& ps = self_of(self);
            const Lock lock(ps.mutex);
            const MemoryStats mem = ps.s.memory();
            py::dict d;
            d["node_bytes"] = mem.node_bytes;
            d["ref_bytes"] = mem.ref_bytes;
            d["triangle_bytes"] = mem.triangle_bytes;
            d["total_bytes"] = mem.total();
            d["nodes"] = ps.s.node_count();
            return d;
          },
          "Bytes held: node_bytes, ref_bytes, triangle_bytes, total_bytes, and the node count.")
      .def_property_readonly("name", [](py::handle self) { return self_of(self).s.name(); })
      .def_property_readonly("triangle_count", [](py::handle self) { return self_of(self).s.triangle_count(); })
      .def_property_readonly("vertex_count", [](py::handle self) { return self_of(self).s.vertex_count(); })
      .def_property_readonly("moves", [](py::handle self) { return self_of(self).s.moves(); },
                             "Whether it is a motion-blur structure (built with close=).")
      .def("describe", [](py::handle self) {
        const PyStructure& ps = self_of(self);
        const Lock lock(ps.mutex);
        return ps.s.describe();
      })
      .def("__repr__", [](py::handle self) {
        try {
          const PyStructure& ps = self_of(self);
          return "<atracer.Structure '" + ps.s.name() + "', " + std::to_string(ps.s.triangle_count()) + " triangles>";
        } catch (const py::value_error&) {
          return std::string("<atracer.Structure, never built>");
        }
      });

  bind_animation(m);

  m.def(
      "load_scene",
      [](py::handle path_or_name, py::handle frame, py::handle scene_root, py::handle fps) {
        const std::string p = path_arg(path_or_name, "path_or_catalog_name");
        const auto f = static_cast<std::size_t>(int_arg(frame, "frame", 0, std::numeric_limits<std::int32_t>::max()));
        const std::string root = path_arg(scene_root, "scene_root");
        const auto rate = fps.is_none() ? 0u : static_cast<unsigned>(int_arg(fps, "fps", 1, 1000));
        Mesh mesh;
        {
          const py::gil_scoped_release release;
          mesh = load_mesh(p, f, root, rate);
        }
        return mesh_arrays(mesh);
      },
      py::arg("path_or_catalog_name"), py::arg("frame") = 0, py::arg("scene_root") = "", py::arg("fps") = py::none(),
      "One frame of a scene file or catalog scene: (vertices (N,3) float32, indices (M,3) uint32), world space; "
      "a glTF file's frame k is at k / fps seconds (fps None: the catalog's, else 30).");

  m.def(
      "render",
      [](py::handle scene, py::handle structure, py::handle width, py::handle height, py::handle mode, py::handle frame,
         py::handle spp, py::handle threads, py::handle watertight, py::handle scene_root) {
        return render_image(path_arg(scene, "scene"), structure_arg(structure),
                            static_cast<unsigned>(int_arg(width, "width", 1, 16384)),
                            static_cast<unsigned>(int_arg(height, "height", 1, 16384)), str_arg(mode, "mode"),
                            static_cast<std::size_t>(int_arg(frame, "frame", 0, std::numeric_limits<std::int32_t>::max())),
                            static_cast<unsigned>(int_arg(spp, "spp", 1, 1 << 20)), threads_arg(threads),
                            bool_arg(watertight, "watertight"), path_arg(scene_root, "scene_root"));
      },
      py::arg("scene"), py::arg("structure") = "sbvh", py::arg("width") = 512, py::arg("height") = 512,
      py::arg("mode") = "raycast", py::arg("frame") = 0, py::arg("spp") = 1, py::arg("threads") = 0,
      py::arg("watertight") = false, py::arg("scene_root") = "",
      "Renders a frame of a scene file or catalog scene with the scene's camera: an (H,W,3) float32 array of "
      "linear radiance (mode: raycast, whitted, ao or path).");
}
