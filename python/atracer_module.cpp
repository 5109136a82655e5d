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
#include "atracer/atracer.h"
#include "atracer/render/integrators.h"
#include "atracer/render/renderer.h"
#include "atracer/scene/catalog.h"
#include "atracer/util/parallel.h"
#include "atracer/util/parse.h"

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

/// tmin or tmax: one number for every ray, or one per ray (read in place).
struct PerRay {
  FloatArray values;
  bool scalar = true;
  float value = 0.0f;
  float operator[](std::size_t i) const { return scalar ? value : values.data()[i]; }
};

PerRay per_ray(py::handle obj, std::size_t n, const char* what) {
  if (PyFloat_CheckExact(obj.ptr())) return {FloatArray(), true, static_cast<float>(PyFloat_AS_DOUBLE(obj.ptr()))};
  const py::array a = as_array(obj, what);
  FloatArray f = as_floats(a, what);
  if (a.ndim() == 0) return {FloatArray(), true, f.data()[0]};
  if (a.ndim() != 1 || static_cast<std::size_t>(a.shape(0)) != n)
    throw py::value_error(std::string(what) + " must be a number or have shape (" + std::to_string(n) + ",), got " + shape_of(a));
  return {std::move(f), false, 0.0f};
}

std::vector<Ray> make_rays(py::handle origins, py::handle directions, py::handle tmin, py::handle tmax) {
  const FloatArray o = points(origins, "origins"), d = points(directions, "directions");
  if (o.shape(0) != d.shape(0))
    throw py::value_error("origins and directions differ in length: " + std::to_string(o.shape(0)) + " and " +
                          std::to_string(d.shape(0)));
  const auto n = static_cast<std::size_t>(o.shape(0));
  const PerRay lo = per_ray(tmin, n, "tmin"), hi = per_ray(tmax, n, "tmax");
  std::vector<Ray> rays(n);
  const float* op = o.data();
  const float* dp = d.data();
  for (std::size_t i = 0; i < n; ++i)
    rays[i] = {{op[3 * i], op[3 * i + 1], op[3 * i + 2]}, lo[i], {dp[3 * i], dp[3 * i + 1], dp[3 * i + 2]}, hi[i]};
  return rays;
}

/// A Python integer (or NumPy integer) in [lo, hi]; anything else is a ValueError.
long long int_arg(py::handle obj, const char* what, long long lo, long long hi) {
  if (py::isinstance<py::bool_>(obj) || !py::hasattr(obj, "__index__"))
    throw py::value_error(std::string(what) + " must be an integer, got " + py::repr(obj).cast<std::string>());
  const py::int_ i = py::reinterpret_steal<py::int_>(PyNumber_Index(obj.ptr()));
  if (!i) {  // an array of several integers has __index__, which raises TypeError
    PyErr_Clear();
    throw py::value_error(std::string(what) + " must be an integer, got " + py::repr(obj).cast<std::string>());
  }
  int overflow = 0;
  const long long v = PyLong_AsLongLongAndOverflow(i.ptr(), &overflow);
  if (overflow != 0 || v < lo || v > hi)
    throw py::value_error(std::string(what) + " must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " +
                          py::repr(obj).cast<std::string>());
  return v;
}

/// True or False: a Python bool, a NumPy bool scalar or a 0-d bool array.
/// Anything else (an array of bools, 1, "no") is a ValueError, never a cast error.
bool bool_arg(py::handle obj, const char* what) {
  if (py::isinstance<py::bool_>(obj)) return obj.ptr() == Py_True;
  const bool numpy_bool = py::isinstance(obj, py::module_::import("numpy").attr("bool_")) ||
                          (py::isinstance<py::array>(obj) && py::reinterpret_borrow<py::array>(obj).ndim() == 0 &&
                           py::reinterpret_borrow<py::array>(obj).dtype().kind() == 'b');
  if (numpy_bool) {
    const int truth = PyObject_IsTrue(obj.ptr());
    if (truth < 0) throw py::error_already_set();
    return truth == 1;
  }
  throw py::value_error(std::string(what) + " must be True or False, got " + cap_token(py::repr(obj).cast<std::string>(), 80));
}

std::string no_nul(std::string s, const char* what) {
  if (s.find('\0') != std::string::npos) throw py::value_error(std::string(what) + " holds a NUL character");
  return s;
}

std::string str_arg(py::handle obj, const char* what) {
  if (!py::isinstance<py::str>(obj)) throw py::value_error(std::string(what) + " must be a str, got " + py::repr(obj).cast<std::string>());
  return no_nul(obj.cast<std::string>(), what);
}

/// A str, bytes or os.PathLike path, as the file system sees it.
std::string path_arg(py::handle obj, const char* what) {
  const py::module_ os = py::module_::import("os");
  py::object p;
  try {
    p = os.attr("fsencode")(obj);
  } catch (py::error_already_set&) {
    throw py::value_error(std::string(what) + " must be a path (str, bytes or os.PathLike), got " +
                          py::repr(obj).cast<std::string>());
  }
  return no_nul(p.cast<std::string>(), what);
}

unsigned threads_arg(py::handle obj) { return static_cast<unsigned>(int_arg(obj, "threads", 0, 4096)); }

BuildConfig config_of(py::handle bins, py::handle max_leaf, py::handle threads, py::handle watertight, py::handle split,
                      py::handle leaf_layout) {
  BuildConfig c;
  c.bins = static_cast<unsigned>(int_arg(bins, "bins", 2, 4096));
  c.max_leaf = static_cast<unsigned>(int_arg(max_leaf, "max_leaf", 1, 1024));
  c.threads = threads_arg(threads);
  c.watertight = bool_arg(watertight, "watertight");
  const std::string rule = str_arg(split, "split");
  if (!parse_four_way_split(rule, c.split))
    throw py::value_error("split must be " + std::string(kFourWaySplitNames) + ", got " + quote_token(rule));
  const std::string layout = str_arg(leaf_layout, "leaf_layout");
  if (!parse_leaf_layout(layout, c.leaf_layout))
    throw py::value_error("leaf_layout must be copy or index, got " + quote_token(layout));
  return c;
}

std::string structure_arg(py::handle obj) {
  std::string name = str_arg(obj, "the structure name");
  const auto names = structures();
  if (std::find(names.begin(), names.end(), name) != names.end() || name == "qbvh") return name;
  std::string known;
  for (const auto& n : names) known += (known.empty() ? "" : ", ") + n;
  throw py::value_error("unknown structure " + quote_token(name) + " (known: " + known + ")");
}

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
  if (mode == "path") rs.tonemap = ToneMap::Reinhard;
  std::unique_ptr<Integrator> integrator = make_integrator(mode);
  std::vector<Vec3> linear;
  {
    const py::gil_scoped_release release;
    const Scene scene = load_named_or_path(scene_name, scene_root);
    const FrameData data(scene, frame);  // checks the frame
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
                       py::handle threads, py::handle watertight, py::handle split, py::handle leaf_layout) {
             const std::string n = structure_arg(name);
             const BuildConfig config = config_of(bins, max_leaf, threads, watertight, split, leaf_layout);
             const FloatArray v = points(vertices, "vertices");
             const std::vector<Index3> t = triangles(indices, static_cast<std::size_t>(v.shape(0)));
             const py::gil_scoped_release release;
             return std::make_unique<PyStructure>(Structure(n, as_vec3(v), t, config));
           }),
           py::arg("name"), py::arg("vertices"), py::arg("indices"), py::arg("bins") = 8, py::arg("max_leaf") = 16,
           py::arg("threads") = 0, py::arg("watertight") = false,
           py::arg("split") = four_way_split_name(BuildConfig{}.split), py::arg("leaf_layout") = "copy",
           "Builds structure `name` over (N,3) float32 vertices and (M,3) uint32 indices. threads: build and "
           "trace threads (0: every core). watertight: the watertight triangle test. split: the 4-way split "
           "rule of sbih, sbih2, sbih2x8 and sbih2x16 (thesis, optimal, interval, visit, wide or binary, as --split). "
           "leaf_layout: copy (triangle copies in SIMD packs) or index (ids only; honoured by bih, kdtree, "
           "sbih, sbih2, sbih2x8 and sbih2x16, as --leaf-layout).")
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
          [](py::handle self, py::handle vertices) {
            PyStructure& ps = self_of(self);
            const FloatArray v = points(vertices, "vertices");  // Structure::refit checks the count
            const py::gil_scoped_release release;
            const std::unique_lock<std::shared_mutex> lock(ps.mutex);  // no query runs while it changes
            ps.s.refit(as_vec3(v));
          },
          py::arg("vertices"), "New positions for the same triangles (refits in linear time).")
      .def(
          "intersect",
          [](py::handle self, py::handle origins, py::handle directions, py::handle tmin, py::handle tmax) {
            const PyStructure& ps = self_of(self);
            std::vector<Ray> rays = make_rays(origins, directions, tmin, tmax);
            std::vector<Hit> hits(rays.size());
            {
              const py::gil_scoped_release release;
              const Lock lock(ps.mutex);
              ps.s.intersect(rays, hits);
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
          "(0xFFFFFFFF on a miss), u and v (barycentrics of vertices 1 and 2). A ray that cannot be traced (tmin < 0, "
          "tmin > tmax, a non-finite value, a coordinate beyond 1e12, a direction whose largest component is below 1e-3) "
          "raises ValueError naming the ray, before any is traced.")
      .def(
          "occluded",
          [](py::handle self, py::handle origins, py::handle directions, py::handle tmin, py::handle tmax) {
            const PyStructure& ps = self_of(self);
            const std::vector<Ray> rays = make_rays(origins, directions, tmin, tmax);
            py::array_t<bool> out(static_cast<py::ssize_t>(rays.size()));
            static_assert(sizeof(bool) == sizeof(std::uint8_t));
            {
              const py::gil_scoped_release release;
              const Lock lock(ps.mutex);
              ps.s.occluded(rays, std::span<std::uint8_t>(reinterpret_cast<std::uint8_t*>(out.mutable_data()), rays.size()));
            }
            return out;
          },
          py::arg("origins"), py::arg("directions"), py::arg("tmin") = 0.0f,
          py::arg("tmax") = std::numeric_limits<float>::infinity(),
          "Whether anything is hit in (tmin, tmax), per ray: a bool array. Rays are checked as intersect's.")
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

  m.def(
      "load_scene",
      [](py::handle path_or_name, py::handle frame, py::handle scene_root) {
        const std::string p = path_arg(path_or_name, "path_or_catalog_name");
        const auto f = static_cast<std::size_t>(int_arg(frame, "frame", 0, std::numeric_limits<std::int32_t>::max()));
        const std::string root = path_arg(scene_root, "scene_root");
        Mesh mesh;
        {
          const py::gil_scoped_release release;
          mesh = load_mesh(p, f, root);
        }
        return mesh_arrays(mesh);
      },
      py::arg("path_or_catalog_name"), py::arg("frame") = 0, py::arg("scene_root") = "",
      "One frame of a scene file or catalog scene: (vertices (N,3) float32, indices (M,3) uint32).");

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
