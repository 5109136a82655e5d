// The Python extension atracer._atracer (pybind11): the public C++ API
// (atracer/atracer.h) over NumPy arrays, plus the renderer. Arguments are
// checked here, so a wrong shape, dtype or index is a ValueError with a clear
// message and never reaches the library. Tracing and building release the GIL.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <limits>
#include <thread>

#include "atracer/accel/accel.h"
#include "atracer/atracer.h"
#include "atracer/render/integrators.h"
#include "atracer/render/renderer.h"
#include "atracer/scene/catalog.h"

namespace py = pybind11;

namespace atracer {
namespace {

using FloatArray = py::array_t<float, py::array::c_style | py::array::forcecast>;

std::string shape_of(const py::array& a) {
  std::string s = "(";
  for (py::ssize_t d = 0; d < a.ndim(); ++d) s += (d ? ", " : "") + std::to_string(a.shape(d));
  return s + (a.ndim() == 1 ? ",)" : ")");
}

py::array as_array(py::handle obj, const std::string& what) {
  py::array a = py::array::ensure(obj);
  if (!a) throw py::value_error(what + " must be an array-like of numbers");
  return a;
}

/// The array as contiguous float32; only real numbers qualify.
FloatArray as_floats(const py::array& a, const std::string& what) {
  const char kind = a.dtype().kind();
  if (kind != 'f' && kind != 'i' && kind != 'u')
    throw py::value_error(what + " must hold real numbers (float32), got dtype " + py::str(a.dtype()).cast<std::string>());
  FloatArray f = FloatArray::ensure(a);
  if (!f) throw py::value_error(what + " cannot be converted to float32");
  return f;
}

/// An (N, 3) array of real numbers as float32 (a copy only when needed).
FloatArray points(py::handle obj, const std::string& what) {
  const py::array a = as_array(obj, what);
  FloatArray f = as_floats(a, what);
  if (a.ndim() != 2 || a.shape(1) != 3) throw py::value_error(what + " must have shape (N, 3), got " + shape_of(a));
  return f;
}

std::span<const Vec3> as_vec3(const FloatArray& a) {
  static_assert(sizeof(Vec3) == 3 * sizeof(float));
  return {reinterpret_cast<const Vec3*>(a.data()), static_cast<std::size_t>(a.shape(0))};
}

/// (M, 3) integer indices, each in [0, vertices).
std::vector<Index3> triangles(py::handle obj, std::size_t vertices) {
  const py::array a = as_array(obj, "indices");
  const char kind = a.dtype().kind();
  if (kind != 'i' && kind != 'u')
    throw py::value_error("indices must be integers (uint32), got dtype " + py::str(a.dtype()).cast<std::string>());
  if (a.ndim() != 2 || a.shape(1) != 3) throw py::value_error("indices must have shape (M, 3), got " + shape_of(a));
  const auto wide = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>::ensure(
      kind == 'u' && a.itemsize() == 8 ? py::array(a.attr("clip")(0, std::numeric_limits<std::int64_t>::max())) : a);
  std::vector<Index3> out(static_cast<std::size_t>(a.shape(0)));
  const std::int64_t* p = wide.data();
  for (std::size_t t = 0; t < out.size(); ++t)
    for (int k = 0; k < 3; ++k) {
      const std::int64_t i = p[3 * t + static_cast<std::size_t>(k)];
      if (i < 0 || static_cast<std::uint64_t>(i) >= vertices)
        throw py::value_error("indices[" + std::to_string(t) + ", " + std::to_string(k) + "] is " + std::to_string(i) +
                              ", outside the " + std::to_string(vertices) + " vertices");
      out[t][static_cast<std::size_t>(k)] = static_cast<std::uint32_t>(i);
    }
  return out;
}

/// tmin or tmax: one number for every ray, or one per ray.
std::vector<float> per_ray(py::handle obj, std::size_t n, const char* what) {
  const py::array a = as_array(obj, what);
  const FloatArray f = as_floats(a, what);
  if (a.ndim() == 0) return std::vector<float>(n, f.data()[0]);
  if (a.ndim() != 1 || static_cast<std::size_t>(a.shape(0)) != n)
    throw py::value_error(std::string(what) + " must be a number or have shape (" + std::to_string(n) + ",), got " + shape_of(a));
  return {f.data(), f.data() + n};
}

std::vector<Ray> make_rays(py::handle origins, py::handle directions, py::handle tmin, py::handle tmax) {
  const FloatArray o = points(origins, "origins"), d = points(directions, "directions");
  if (o.shape(0) != d.shape(0))
    throw py::value_error("origins and directions differ in length: " + std::to_string(o.shape(0)) + " and " +
                          std::to_string(d.shape(0)));
  const auto n = static_cast<std::size_t>(o.shape(0));
  const std::vector<float> lo = per_ray(tmin, n, "tmin"), hi = per_ray(tmax, n, "tmax");
  std::vector<Ray> rays(n);
  const float* op = o.data();
  const float* dp = d.data();
  for (std::size_t i = 0; i < n; ++i)
    rays[i] = {{op[3 * i], op[3 * i + 1], op[3 * i + 2]}, lo[i], {dp[3 * i], dp[3 * i + 1], dp[3 * i + 2]}, hi[i]};
  return rays;
}

unsigned threads_arg(int threads) {
  if (threads < 0) throw py::value_error("threads must be 0 (every core) or more, got " + std::to_string(threads));
  return static_cast<unsigned>(threads);
}

BuildConfig config_of(int bins, int max_leaf, int threads, bool watertight) {
  if (bins < 2 || bins > 4096) throw py::value_error("bins must be in [2, 4096], got " + std::to_string(bins));
  if (max_leaf < 1 || max_leaf > 1024) throw py::value_error("max_leaf must be in [1, 1024], got " + std::to_string(max_leaf));
  BuildConfig c;
  c.bins = static_cast<unsigned>(bins);
  c.max_leaf = static_cast<unsigned>(max_leaf);
  c.threads = threads_arg(threads);
  c.watertight = watertight;
  return c;
}

void check_name(const std::string& name) {
  const auto names = structures();
  if (std::find(names.begin(), names.end(), name) != names.end() || name == "qbvh") return;
  std::string known;
  for (const auto& n : names) known += (known.empty() ? "" : ", ") + n;
  throw py::value_error("unknown structure '" + name + "' (known: " + known + ")");
}

py::tuple mesh_arrays(const Mesh& mesh) {
  py::array_t<float> v({static_cast<py::ssize_t>(mesh.vertices.size()), py::ssize_t{3}});
  py::array_t<std::uint32_t> t({static_cast<py::ssize_t>(mesh.triangles.size()), py::ssize_t{3}});
  std::memcpy(v.mutable_data(), mesh.vertices.data(), mesh.vertices.size() * sizeof(Vec3));
  std::memcpy(t.mutable_data(), mesh.triangles.data(), mesh.triangles.size() * sizeof(Index3));
  return py::make_tuple(v, t);
}

py::array_t<float> render_image(const std::string& scene_name, const std::string& structure, int width, int height,
                                const std::string& mode, std::size_t frame, int spp, int threads, bool watertight,
                                const std::string& scene_root) {
  check_name(structure);
  if (width < 1 || height < 1 || width > 16384 || height > 16384)
    throw py::value_error("width and height must be in [1, 16384], got " + std::to_string(width) + " x " + std::to_string(height));
  if (spp < 1) throw py::value_error("spp must be at least 1, got " + std::to_string(spp));
  RenderSettings rs;
  rs.width = static_cast<unsigned>(width);
  rs.height = static_cast<unsigned>(height);
  rs.spp = static_cast<unsigned>(spp);
  rs.threads = threads_arg(threads) ? threads_arg(threads) : std::max(1u, std::thread::hardware_concurrency());
  rs.seed = frame;
  if (mode == "path") rs.tonemap = ToneMap::Reinhard;
  std::unique_ptr<Integrator> integrator = make_integrator(mode);
  std::vector<Vec3> linear;
  {
    const py::gil_scoped_release release;
    const Scene scene = load_named_or_path(scene_name, scene_root);
    if (frame >= scene.frame_count())
      throw Error(scene_name, 0, "frame " + std::to_string(frame) + " does not exist (the scene has " +
                                     std::to_string(scene.frame_count()) + ")");
    const FrameData data(scene, frame);
    BuildConfig config;
    config.watertight = watertight;
    config.threads = rs.threads;
    auto accel = make_accel(structure);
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
  py::register_exception<Error>(m, "Error", PyExc_ValueError);

  m.def("structures", &structures, "The names of every structure compiled in.");

  py::class_<Structure>(m, "Structure", "A built acceleration structure over a triangle mesh (it keeps a copy).")
      .def(py::init([](const std::string& name, py::handle vertices, py::handle indices, int bins, int max_leaf,
                       int threads, bool watertight) {
             check_name(name);
             const BuildConfig config = config_of(bins, max_leaf, threads, watertight);
             const FloatArray v = points(vertices, "vertices");
             const std::vector<Index3> t = triangles(indices, static_cast<std::size_t>(v.shape(0)));
             const py::gil_scoped_release release;
             return Structure(name, as_vec3(v), t, config);
           }),
           py::arg("name"), py::arg("vertices"), py::arg("indices"), py::arg("bins") = 8, py::arg("max_leaf") = 16,
           py::arg("threads") = 0, py::arg("watertight") = false,
           "Builds structure `name` over (N,3) float32 vertices and (M,3) uint32 indices. threads: build and "
           "trace threads (0: every core). watertight: the watertight triangle test.")
      .def_static(
          "load",
          [](const std::string& path, py::handle vertices, py::handle indices, int threads) {
            const FloatArray v = points(vertices, "vertices");
            const std::vector<Index3> t = triangles(indices, static_cast<std::size_t>(v.shape(0)));
            const unsigned th = threads_arg(threads);
            const py::gil_scoped_release release;
            return Structure::load(path, as_vec3(v), t, th);
          },
          py::arg("path"), py::arg("vertices"), py::arg("indices"), py::arg("threads") = 0,
          "Loads a structure saved with save() (or `atracer build -o`) for these vertices and indices.")
      .def(
          "refit",
          [](Structure& s, py::handle vertices) {
            const FloatArray v = points(vertices, "vertices");
            if (static_cast<std::size_t>(v.shape(0)) != s.vertex_count())
              throw py::value_error("refit needs " + std::to_string(s.vertex_count()) + " vertices, got " +
                                    std::to_string(v.shape(0)));
            const py::gil_scoped_release release;
            s.refit(as_vec3(v));
          },
          py::arg("vertices"), "New positions for the same triangles (refits in linear time).")
      .def(
          "intersect",
          [](const Structure& s, py::handle origins, py::handle directions, py::handle tmin, py::handle tmax) {
            std::vector<Ray> rays = make_rays(origins, directions, tmin, tmax);
            std::vector<Hit> hits(rays.size());
            {
              const py::gil_scoped_release release;
              s.intersect(rays, hits);
            }
            const auto n = static_cast<py::ssize_t>(rays.size());
            py::array_t<float> t(n), u(n), v(n);
            py::array_t<std::uint32_t> prim(n);
            float* tp = t.mutable_data();
            float* up = u.mutable_data();
            float* vp = v.mutable_data();
            std::uint32_t* pp = prim.mutable_data();
            for (std::size_t i = 0; i < hits.size(); ++i) {
              tp[i] = hits[i].t;
              pp[i] = hits[i].prim;
              up[i] = hits[i].u;
              vp[i] = hits[i].v;
            }
            py::dict d;
            d["t"] = t;
            d["prim"] = prim;
            d["u"] = u;
            d["v"] = v;
            return d;
          },
          py::arg("origins"), py::arg("directions"), py::arg("tmin") = 0.0f,
          py::arg("tmax") = std::numeric_limits<float>::infinity(),
          "Closest hits of (N,3) origins and directions in (tmin, tmax): a dict of arrays t (inf on a miss), prim "
          "(0xFFFFFFFF on a miss), u and v (barycentrics of vertices 1 and 2).")
      .def(
          "occluded",
          [](const Structure& s, py::handle origins, py::handle directions, py::handle tmin, py::handle tmax) {
            const std::vector<Ray> rays = make_rays(origins, directions, tmin, tmax);
            py::array_t<bool> out(static_cast<py::ssize_t>(rays.size()));
            static_assert(sizeof(bool) == sizeof(std::uint8_t));
            {
              const py::gil_scoped_release release;
              s.occluded(rays, std::span<std::uint8_t>(reinterpret_cast<std::uint8_t*>(out.mutable_data()), rays.size()));
            }
            return out;
          },
          py::arg("origins"), py::arg("directions"), py::arg("tmin") = 0.0f,
          py::arg("tmax") = std::numeric_limits<float>::infinity(),
          "Whether anything is hit in (tmin, tmax), per ray: a bool array.")
      .def(
          "save",
          [](const Structure& s, const std::string& path) {
            const py::gil_scoped_release release;
            s.save(path);
          },
          py::arg("path"), "Writes the structure to a file (atomically).")
      .def(
          "memory",
          [](const Structure& s) {
            const MemoryStats m = s.memory();
            py::dict d;
            d["node_bytes"] = m.node_bytes;
            d["ref_bytes"] = m.ref_bytes;
            d["triangle_bytes"] = m.triangle_bytes;
            d["total_bytes"] = m.total();
            d["nodes"] = s.node_count();
            return d;
          },
          "Bytes held: node_bytes, ref_bytes, triangle_bytes, total_bytes, and the node count.")
      .def_property_readonly("name", &Structure::name)
      .def_property_readonly("triangle_count", &Structure::triangle_count)
      .def_property_readonly("vertex_count", &Structure::vertex_count)
      .def("describe", &Structure::describe)
      .def("__repr__", [](const Structure& s) {
        return "<atracer.Structure '" + s.name() + "', " + std::to_string(s.triangle_count()) + " triangles>";
      });

  m.def(
      "load_scene",
      [](const std::string& path_or_name, long long frame, const std::string& scene_root) {
        if (frame < 0) throw py::value_error("frame must be 0 or more, got " + std::to_string(frame));
        Mesh mesh;
        {
          const py::gil_scoped_release release;
          mesh = load_mesh(path_or_name, static_cast<std::size_t>(frame), scene_root);
        }
        return mesh_arrays(mesh);
      },
      py::arg("path_or_catalog_name"), py::arg("frame") = 0, py::arg("scene_root") = "",
      "One frame of a scene file or catalog scene: (vertices (N,3) float32, indices (M,3) uint32).");

  m.def(
      "render",
      [](const std::string& scene, const std::string& structure, int width, int height, const std::string& mode,
         long long frame, int spp, int threads, bool watertight, const std::string& scene_root) {
        if (frame < 0) throw py::value_error("frame must be 0 or more, got " + std::to_string(frame));
        return render_image(scene, structure, width, height, mode, static_cast<std::size_t>(frame), spp, threads,
                            watertight, scene_root);
      },
      py::arg("scene"), py::arg("structure") = "sbvh", py::arg("width") = 512, py::arg("height") = 512,
      py::arg("mode") = "raycast", py::arg("frame") = 0, py::arg("spp") = 1, py::arg("threads") = 0,
      py::arg("watertight") = false, py::arg("scene_root") = "",
      "Renders a frame of a scene file or catalog scene with the scene's camera: an (H,W,3) float32 array of "
      "linear radiance (mode: raycast, whitted, ao or path).");
}
