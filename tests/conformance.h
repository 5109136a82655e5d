#pragma once
// The conformance check every structure must pass: closest hit and any hit
// against brute force on the same rays.
#include <gtest/gtest.h>

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <type_traits>

#include "atracer/accel/accel.h"
#include "atracer/render/renderer.h"
#include "atracer/util/parallel.h"
#include "atracer/util/rng.h"
#include "test_util.h"

namespace atracer::test {

/// The ray classes of the conformance test, over 10,000 rays in all.
inline std::vector<Ray> conformance_rays(const SceneView& view, const Camera& camera, std::uint64_t seed,
                                         unsigned scale = 1) {
  std::vector<Ray> rays;
  Rng rng(seed);
  const BBox box = view.bounds();
  const Vec3 c = box.center();
  const float diag = std::max(length(box.extent()), 1e-3f);
  const BBox outer(box.lo - Vec3{diag, diag, diag} * 0.5f, box.hi + Vec3{diag, diag, diag} * 0.5f);
  auto in = [&](const BBox& b) {
    return Vec3{rng.uniform(b.lo.x, b.hi.x), rng.uniform(b.lo.y, b.hi.y), rng.uniform(b.lo.z, b.hi.z)};
  };
  auto unit = [&] {
    for (;;) {
      const Vec3 v{rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)};
      if (dot(v, v) > 1e-3f && dot(v, v) <= 1) return normalize(v);
    }
  };
  auto add = [&](Vec3 o, Vec3 d) { rays.push_back({o, 0.0f, d, kInfinity}); };
  // 1. camera rays, 50 x 50
  const unsigned g = 50 * scale;
  const PinholeCamera cam(camera, g, g);
  for (unsigned y = 0; y < g; ++y)
    for (unsigned x = 0; x < g; ++x) rays.push_back(cam.ray(static_cast<float>(x) + 0.5f, static_cast<float>(y) + 0.5f));
  // 2. random origins around the scene, random directions
  for (unsigned i = 0; i < 2500 * scale; ++i) add(in(outer), unit());
  // 3. axis-parallel rays
  for (unsigned i = 0; i < 1500 * scale; ++i) {
    Vec3 d{0, 0, 0};
    d[rng.below(3)] = rng.below(2) ? 1.0f : -1.0f;
    add(in(outer), d);
  }
  // 4. rays starting inside the scene's bounds
  for (unsigned i = 0; i < 1500 * scale; ++i) add(in(box), unit());
  // 5. rays aimed exactly at vertices and at points on edges, from outside
  const auto n = static_cast<std::uint32_t>(view.triangle_count());
  for (unsigned i = 0; i < 2000 * scale; ++i) {
    const Triangle t = view.triangle(rng.below(n));
    const Vec3 corners[3] = {t.p0, t.p1, t.p2};
    const unsigned k = rng.below(3);
    Vec3 target = corners[k];
    if (i % 2) target = corners[k] + (corners[(k + 1) % 3] - corners[k]) * rng.uniform();
    const Vec3 o = c + unit() * diag;
    add(o, target - o);
  }
  // 6. axis-parallel rays aimed exactly at vertices
  for (unsigned i = 0; i < 500 * scale; ++i) {
    const Triangle t = view.triangle(rng.below(n));
    Vec3 d{0, 0, 0};
    const unsigned a = rng.below(3);
    d[a] = 1.0f;
    Vec3 o = t.p0;
    o[a] = box.lo[a] - 0.25f * diag;
    add(o, d);
  }
  return rays;
}

/// Brute-force answers for a ray set, computed once and compared with every structure.
struct Reference {
  std::vector<Hit> hits;
  std::vector<std::uint8_t> occluded_half;  ///< Any hit with tmax = half the closest t (or 1 on a miss).
};

inline float half_tmax(const Hit& h) { return h.valid() ? 0.5f * h.t : 1.0f; }

/// brute_reference() without its cache.
inline Reference trace_brute_reference(const SceneView& view, const std::vector<Ray>& rays, bool watertight) {
  auto brute = make_accel("brute");
  BuildConfig config;
  config.watertight = watertight;
  brute->build(view, config);
  Reference ref;
  ref.hits.resize(rays.size());
  ref.occluded_half.resize(rays.size());
  const std::size_t chunk = 256;
  parallel_for((rays.size() + chunk - 1) / chunk, 2, [&](std::size_t c, unsigned) {
    for (std::size_t i = c * chunk; i < std::min(rays.size(), (c + 1) * chunk); ++i) {
      Ray r = rays[i];
      brute->intersect(r, ref.hits[i]);
      Ray h = rays[i];
      h.tmax = half_tmax(ref.hits[i]);
      ref.occluded_half[i] = brute->occluded(h) ? 1 : 0;
    }
  });
  return ref;
}

namespace detail {
inline std::uint64_t fnv1a(std::uint64_t h, const void* data, std::size_t bytes) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (std::size_t i = 0; i < bytes; ++i) h = (h ^ p[i]) * 1099511628211ull;
  return h;
}
}  // namespace detail

/// Brute-force answers for `rays` on `view`, kept in the folder `dir`.
/// `watertight`: traced with the watertight test (--watertight).
///
/// ctest runs each test in its own process, and the tests parameterised by
/// structure compare each structure with the same reference (the shared
/// bunny's took 93% of such a test's time): the answers are kept in a file
/// named by a hash of the positions, indices, rays, the mode and this test
/// binary's size and modification time (a rebuild may change brute force),
/// and read back whole (the file's size is checked) instead of traced again.
/// A file is written under a temporary name and renamed, so a reader never
/// sees half of one.
inline Reference cached_brute_reference(const std::filesystem::path& dir, const SceneView& view, const std::vector<Ray>& rays,
                                        bool watertight) {
  static_assert(std::is_trivially_copyable_v<Hit> && std::is_trivially_copyable_v<Ray> &&
                std::is_trivially_copyable_v<Vec3>);
  namespace fs = std::filesystem;
  std::uint64_t h = 14695981039346656037ull;
  const auto add = [&h](const void* data, std::size_t bytes) {
    h = detail::fnv1a(h, &bytes, sizeof bytes);
    h = detail::fnv1a(h, data, bytes);
  };
  add(view.positions.data(), view.positions.size_bytes());
  add(view.indices.data(), view.indices.size_bytes());
  add(rays.data(), rays.size() * sizeof(Ray));
  add(&watertight, sizeof watertight);
  std::error_code ec;
  const fs::path exe = fs::canonical("/proc/self/exe", ec);
  const auto size = ec ? 0 : fs::file_size(exe, ec);
  const auto mtime = ec ? 0 : fs::last_write_time(exe, ec).time_since_epoch().count();
  add(&size, sizeof size);
  add(&mtime, sizeof mtime);
  char name[32];
  std::snprintf(name, sizeof name, "%016llx.ref", static_cast<unsigned long long>(h));
  const fs::path path = dir / name;
  const std::size_t n = rays.size(), bytes = n * sizeof(Hit) + n;
  Reference ref;
  if (!ec && fs::exists(path, ec) && fs::file_size(path, ec) == bytes) {
    std::ifstream in(path, std::ios::binary);
    ref.hits.resize(n);
    ref.occluded_half.resize(n);
    in.read(reinterpret_cast<char*>(ref.hits.data()), static_cast<std::streamsize>(n * sizeof(Hit)));
    in.read(reinterpret_cast<char*>(ref.occluded_half.data()), static_cast<std::streamsize>(n));
    if (in) return ref;
  }
  ref = trace_brute_reference(view, rays, watertight);
  fs::create_directories(dir, ec);
  const fs::path tmp = dir / (std::string(name) + "." + std::to_string(::getpid()));
  {
    std::ofstream out(tmp, std::ios::binary);
    out.write(reinterpret_cast<const char*>(ref.hits.data()), static_cast<std::streamsize>(n * sizeof(Hit)));
    out.write(reinterpret_cast<const char*>(ref.occluded_half.data()), static_cast<std::streamsize>(n));
    if (!out) {  // no cache, the same answers
      out.close();
      fs::remove(tmp, ec);
      return ref;
    }
  }
  fs::rename(tmp, path, ec);
  return ref;
}
/// cached_brute_reference() in ATRACER_TEST_TMP/brute-cache, which every test shares.
inline Reference brute_reference(const SceneView& view, const std::vector<Ray>& rays, bool watertight = false) {
  return cached_brute_reference(std::filesystem::path(ATRACER_TEST_TMP) / "brute-cache", view, rays, watertight);
}

/// Compares one structure with the reference; returns a failure description
/// or "". The rule: the same hit or miss; t within 1e-5 relative (in practice
/// bit-identical: one triangle test for all); another triangle id only for a
/// tie, i.e. when the structure's triangle is itself hit at that t by the test
/// of the structure's mode (a ray through a shared edge hits both).
///
/// The batch calls answer the same rays, each checked by the same rule: once
/// in the rays' own order (the camera rays come first, in rows: coherent
/// packets) and once grouped by direction octant, so that a packet kernel,
/// which takes only rays of one octant, traces every ray in wide, incoherent
/// packets too.
inline std::string compare_with_reference(const Accel& accel, const SceneView& view, const std::vector<Ray>& rays,
                                          const Reference& ref) {
  std::size_t closest_bad = 0, any_bad = 0, ties = 0;
  std::ostringstream first;
  auto check_closest = [&](const char* path, std::size_t i, bool hit, const Hit& h, const Ray& r) {
    const Hit& b = ref.hits[i];
    bool ok = hit == b.valid();
    if (ok && hit) {
      const float tol = 1e-5f * std::fabs(b.t) + 1e-30f;
      ok = std::fabs(h.t - b.t) <= tol && h.t == r.tmax;
      if (ok && h.prim != b.prim) {
        // Accept a tie only when the reported triangle really is hit at that t.
        float tt, u, v;
        const bool in_range = h.prim < view.triangle_count();
        const Triangle t = in_range ? view.triangle(h.prim) : Triangle{};
        const bool hit_there =
            in_range &&
            (accel.watertight() ? intersect_triangle_watertight(ShearedRay(rays[i]), rays[i].tmin, kInfinity, t.p0, t.p1, t.p2, tt, u, v)
                                : intersect_triangle(rays[i].org, rays[i].dir, rays[i].tmin, kInfinity, t.p0, t.p1, t.p2, tt, u, v));
        ok = hit_there && std::fabs(tt - b.t) <= tol;
        if (ok) ++ties;
      }
    }
    if (!ok) {
      if (closest_bad++ == 0)
        first << " first closest-hit mismatch (" << path << "): ray " << i << " org (" << rays[i].org.x << "," << rays[i].org.y << ","
              << rays[i].org.z << ") dir (" << rays[i].dir.x << "," << rays[i].dir.y << "," << rays[i].dir.z
              << "): brute " << (b.valid() ? std::to_string(b.prim) + " t=" + std::to_string(b.t) : "miss") << ", "
              << accel.name() << " " << (hit ? std::to_string(h.prim) + " t=" + std::to_string(h.t) : "miss") << ";";
    }
  };
  auto check_any = [&](const char* path, std::size_t i, bool occ_full, bool occ_half) {
    if (occ_full != ref.hits[i].valid() || occ_half != (ref.occluded_half[i] != 0)) {
      if (any_bad++ == 0) first << " first any-hit mismatch (" << path << "): ray " << i << ";";
    }
  };
  for (std::size_t i = 0; i < rays.size(); ++i) {
    Ray r = rays[i];
    Hit h;
    const bool hit = accel.intersect(r, h);
    check_closest("single ray", i, hit, h, r);
    Ray half = rays[i];
    half.tmax = half_tmax(ref.hits[i]);
    check_any("single ray", i, accel.occluded(rays[i]), accel.occluded(half));
  }
  // Under the sanitizers (which check memory and threads, not arithmetic)
  // the batches take every 4th ray, in the same order.
  const std::size_t stride = kSanitized ? 4 : 1;
  std::vector<std::size_t> in_order, by_octant;
  for (std::size_t i = 0; i < rays.size(); i += stride) in_order.push_back(i);
  by_octant = in_order;
  auto octant = [&](std::size_t i) {
    return (std::signbit(rays[i].dir.x) ? 1 : 0) | (std::signbit(rays[i].dir.y) ? 2 : 0) | (std::signbit(rays[i].dir.z) ? 4 : 0);
  };
  std::stable_sort(by_octant.begin(), by_octant.end(), [&](std::size_t a, std::size_t b) { return octant(a) < octant(b); });
  for (int pass = 0; pass < 2; ++pass) {
    const char* path = pass == 0 ? "batch" : "batch by octant";
    const std::vector<std::size_t>& order = pass == 0 ? in_order : by_octant;
    const std::size_t n = order.size();
    std::vector<Ray> batch(n), half(n);
    for (std::size_t k = 0; k < n; ++k) {
      const std::size_t i = order[k];
      batch[k] = half[k] = rays[i];
      half[k].tmax = half_tmax(ref.hits[i]);
    }
    std::vector<Hit> hits(n);
    std::vector<std::uint8_t> occ_full(n, 2), occ_half(n, 2);
    accel.occluded_batch(batch, occ_full);
    accel.occluded_batch(half, occ_half);
    accel.intersect_batch(batch, hits);
    for (std::size_t k = 0; k < n; ++k) {
      const std::size_t i = order[k];
      // A batch reports a hit by writing it and shortening the ray.
      const bool hit = batch[k].tmax < rays[i].tmax;
      check_closest(path, i, hit, hits[k], batch[k]);
      check_any(path, i, occ_full[k] == 1, occ_half[k] == 1);
      if (occ_full[k] > 1 || occ_half[k] > 1) {
        if (any_bad++ == 0) first << " " << path << " left ray " << i << "'s result unwritten;";
      }
    }
  }
  if (closest_bad == 0 && any_bad == 0) return "";
  std::ostringstream s;
  s << accel.name() << ": " << closest_bad << " closest-hit and " << any_bad << " any-hit mismatches of "
    << rays.size() << " rays (" << ties << " ties)." << first.str();
  return s.str();
}

/// Structures under test: every registered one but the reference itself and
/// Embree, whose own (watertight) triangle test differs in the last bits and
/// is checked separately with a tolerance for edge hits.
inline std::vector<std::string> structures_under_test() {
  std::vector<std::string> out;
  for (const auto& n : accel_names())
    if (n != "brute" && n.rfind("embree", 0) != 0) out.push_back(n);
  return out;
}

}  // namespace atracer::test
