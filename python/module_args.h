#pragma once
// Arguments of the Python module, checked: a wrong shape, dtype, value or
// type is a ValueError naming the argument (shared by atracer_module.cpp and
// animation_binding.cpp).
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <cstring>
#include <limits>
#include <span>
#include <string>
#include <vector>

#include "atracer/accel/accel.h"
#include "atracer/atracer.h"
#include "atracer/util/parse.h"

namespace atracer::pyargs {

namespace py = pybind11;

using FloatArray = py::array_t<float, py::array::c_style | py::array::forcecast>;

inline std::string shape_of(const py::array& a) {
  std::string s = "(";
  for (py::ssize_t d = 0; d < a.ndim(); ++d) s += (d ? ", " : "") + std::to_string(a.shape(d));
  return s + (a.ndim() == 1 ? ",)" : ")");
}

inline py::array as_array(py::handle obj, const std::string& what) {
  py::array a = py::array::ensure(obj);
  if (!a) throw py::value_error(what + " must be an array-like of numbers");
  return a;
}

/// The array as contiguous float32; only real numbers qualify.
inline FloatArray as_floats(const py::array& a, const std::string& what) {
  const char kind = a.dtype().kind();
  if (kind != 'f' && kind != 'i' && kind != 'u')
    throw py::value_error(what + " must hold real numbers (float32), got dtype " + py::str(a.dtype()).cast<std::string>());
  FloatArray f = FloatArray::ensure(a);
  if (!f) throw py::value_error(what + " cannot be converted to float32");
  return f;
}

/// An (N, 3) array of real numbers as float32 (a copy only when needed).
inline FloatArray points(py::handle obj, const std::string& what) {
  const py::array a = as_array(obj, what);
  FloatArray f = as_floats(a, what);
  if (a.ndim() != 2 || a.shape(1) != 3) throw py::value_error(what + " must have shape (N, 3), got " + shape_of(a));
  return f;
}

inline std::span<const Vec3> as_vec3(const FloatArray& a) {
  static_assert(sizeof(Vec3) == 3 * sizeof(float));
  return {reinterpret_cast<const Vec3*>(a.data()), static_cast<std::size_t>(a.shape(0))};
}

/// (M, 3) integer indices, each in [0, vertices).
inline std::vector<Index3> triangles(py::handle obj, std::size_t vertices) {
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

inline PerRay per_ray(py::handle obj, std::size_t n, const char* what) {
  if (PyFloat_CheckExact(obj.ptr())) return {FloatArray(), true, static_cast<float>(PyFloat_AS_DOUBLE(obj.ptr()))};
  const py::array a = as_array(obj, what);
  FloatArray f = as_floats(a, what);
  if (a.ndim() == 0) return {FloatArray(), true, f.data()[0]};
  if (a.ndim() != 1 || static_cast<std::size_t>(a.shape(0)) != n)
    throw py::value_error(std::string(what) + " must be a number or have shape (" + std::to_string(n) + ",), got " + shape_of(a));
  return {std::move(f), false, 0.0f};
}

inline std::vector<Ray> make_rays(py::handle origins, py::handle directions, py::handle tmin, py::handle tmax) {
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

/// times= of intersect and occluded: None (empty: no times), one number for
/// every ray, or one per ray; each in [0, 1] (Structure checks, naming the ray).
inline std::vector<float> ray_times(py::handle obj, std::size_t n) {
  if (obj.is_none()) return {};
  const PerRay t = per_ray(obj, n, "times");
  std::vector<float> out(n);
  for (std::size_t i = 0; i < n; ++i) out[i] = t[i];
  return out;
}

/// A Python integer (or NumPy integer) in [lo, hi]; anything else is a ValueError.
inline long long int_arg(py::handle obj, const char* what, long long lo, long long hi) {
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
inline bool bool_arg(py::handle obj, const char* what) {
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

inline std::string no_nul(std::string s, const char* what) {
  if (s.find('\0') != std::string::npos) throw py::value_error(std::string(what) + " holds a NUL character");
  return s;
}

inline std::string str_arg(py::handle obj, const char* what) {
  if (!py::isinstance<py::str>(obj)) throw py::value_error(std::string(what) + " must be a str, got " + py::repr(obj).cast<std::string>());
  return no_nul(obj.cast<std::string>(), what);
}

/// A str, bytes or os.PathLike path, as the file system sees it.
inline std::string path_arg(py::handle obj, const char* what) {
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

inline unsigned threads_arg(py::handle obj) { return static_cast<unsigned>(int_arg(obj, "threads", 0, kMaxThreads)); }

/// `quality=`: medium, high or auto (BuildQuality).
inline BuildQuality quality_arg(py::handle obj) {
  const std::string q = str_arg(obj, "quality");
  BuildQuality out;
  if (!parse_build_quality(q, out)) throw py::value_error("quality must be medium, high or auto, got " + quote_token(q));
  return out;
}

inline BuildConfig config_of(py::handle bins, py::handle max_leaf, py::handle threads, py::handle watertight, py::handle split,
                             py::handle leaf_layout, py::handle quality) {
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
  c.quality = quality_arg(quality);
  return c;
}

inline std::string structure_arg(py::handle obj) {
  std::string name = str_arg(obj, "the structure name");
  const auto names = structures();
  if (std::find(names.begin(), names.end(), name) != names.end() || name == "qbvh") return name;
  std::string known;
  for (const auto& n : names) known += (known.empty() ? "" : ", ") + n;
  throw py::value_error("unknown structure " + quote_token(name) + " (known: " + known + ")");
}


/// Closest hits as the dict intersect returns: t (inf on a miss), prim
/// (0xFFFFFFFF on a miss), u, v.
inline py::dict hits_dict(const std::vector<Hit>& hits) {
  const auto n = static_cast<py::ssize_t>(hits.size());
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
}

/// Defines atracer.Animation (animation_binding.cpp).
void bind_animation(py::module_& m);

}  // namespace atracer::pyargs
