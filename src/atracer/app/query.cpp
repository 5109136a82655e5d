#include "atracer/app/query.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <ostream>
#include <sstream>

#include "atracer/accel/serialize.h"
#include "atracer/accel/two_level/instanced_accel.h"
#include "atracer/app/render_job.h"
#include "atracer/util/blob.h"
#include "atracer/util/timer.h"
#include "atracer/util/file_io.h"
#include "atracer/util/parallel.h"
#include "atracer/util/parse.h"

namespace atracer {
namespace {
/// A saved structure is one soup's: a scene of instances alone (the forest)
/// has none to save or load one over.
void refuse_soupless(const Scene& scene, const std::string& what) {
  if (scene.instancing && scene.instancing->soupless)
    throw UsageError(what + " needs a triangle soup, and " + quote_token(scene.name) +
                     " is a scene of instances alone (add --flatten where its soup fits in memory)");
}
}  // namespace

namespace {

namespace fs = std::filesystem;

constexpr char kRayMagic[8] = {'A', 'T', 'R', 'A', 'Y', 'S', '1', '\0'};
constexpr char kTimedRayMagic[8] = {'A', 'T', 'R', 'A', 'Y', 'S', '2', '\0'};  ///< Rays with a time (9 floats).
constexpr char kHitMagic[8] = {'A', 'T', 'H', 'I', 'T', 'S', '1', '\0'};
constexpr char kInstanceHitMagic[8] = {'A', 'T', 'H', 'I', 'T', 'S', '2', '\0'};

template <class T>
void put_le(std::string& out, T v) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  if constexpr (std::endian::native == std::endian::big) std::reverse(b, b + sizeof(T));
  out.append(b, sizeof(T));
}
template <class T>
T get_le(const char* p) {
  char b[sizeof(T)];
  std::memcpy(b, p, sizeof(T));
  if constexpr (std::endian::native == std::endian::big) std::reverse(b, b + sizeof(T));
  T v;
  std::memcpy(&v, b, sizeof(T));
  return v;
}

/// The frame query and build use: --frame N, or the first of --frames A:B.
std::size_t chosen_frame(const Options& o, const Scene& scene) {
  const std::size_t frame = o.frames ? 0 : o.query_frame;
  if (frame >= scene.frame_count())
    throw Error(scene.name, 0, "frame " + std::to_string(frame) + " does not exist (the scene has " + std::to_string(scene.frame_count()) + ")");
  return frame;
}

}  // namespace

std::vector<Ray> read_rays(const std::string& path, RayFormat format, std::vector<std::size_t>& invalid, std::vector<float>* times) {
  const std::string data = read_input_file(path, "ray file");
  std::vector<Ray> rays;
  if (times) times->clear();
  // Where a file gives times: every ray's, 0 where a text line gives none.
  auto time_at = [&](std::size_t line_no, float t) {
    if (!times) throw Error(path, line_no, "the ray has a time (motion blur): query it with --shutter S");
    if (!time_in_shutter(t)) throw Error(path, line_no, "the ray's time " + std::to_string(t) + " is not in [0, 1]");
    times->resize(rays.size(), 0.0f);
    times->push_back(t);
  };
  if (format == RayFormat::Binary) {
    const bool timed = data.size() >= 8 && std::memcmp(data.data(), kTimedRayMagic, 8) == 0;
    if (data.size() < 16 || (!timed && std::memcmp(data.data(), kRayMagic, 8) != 0))
      throw Error(path, 0, "not a binary ray file (expected the magic ATRAYS1 or ATRAYS2 and a count)");
    const std::size_t stride = timed ? 36 : 32;
    const auto n = get_le<std::uint64_t>(data.data() + 8);
    if (n > (data.size() - 16) / stride) throw Error(path, 0, "the count " + std::to_string(n) + " is larger than the file holds");
    if ((data.size() - 16) != n * stride) throw Error(path, 0, "the file size does not match the count (" + std::to_string(n) + " rays)");
    rays.reserve(n);
    for (std::size_t i = 0; i < n; ++i) {
      float f[9];
      for (std::size_t k = 0; k < stride / 4; ++k) f[k] = get_le<float>(data.data() + 16 + stride * i + 4 * k);
      if (timed) time_at(0, f[8]);  // binary files have no lines: 0
      rays.push_back({{f[0], f[1], f[2]}, f[6], {f[3], f[4], f[5]}, f[7]});
    }
  } else {
    std::size_t line_no = 0, pos = 0;
    while (pos < data.size()) {
      std::size_t end = data.find('\n', pos);
      if (end == std::string::npos) end = data.size();
      std::string line = data.substr(pos, end - pos);
      pos = end + 1;
      ++line_no;
      if (const auto hash = line.find('#'); hash != std::string::npos) line.resize(hash);
      std::istringstream ls(line);
      std::vector<float> v;
      for (std::string tok; ls >> tok;) {
        char* e = nullptr;
        const float x = std::strtof(tok.c_str(), &e);
        if (e == tok.c_str() || *e != '\0') throw Error(path, line_no, "'" + tok + "' is not a number");
        v.push_back(x);
      }
      if (v.empty()) continue;
      if (v.size() < 6 || v.size() > 9)
        throw Error(path, line_no, "expected 6 numbers (ox oy oz dx dy dz), 8 (with tmin tmax), or either and the ray's time (7 or 9), got " +
                                       std::to_string(v.size()));
      const bool interval = v.size() >= 8;
      if (v.size() == 7 || v.size() == 9) time_at(line_no, v.back());
      rays.push_back({{v[0], v[1], v[2]}, interval ? v[6] : 0.0f, {v[3], v[4], v[5]}, interval ? v[7] : kInfinity});
    }
  }
  if (times && !times->empty()) times->resize(rays.size(), 0.0f);
  for (std::size_t i = 0; i < rays.size(); ++i)
    if (!ray_is_traceable(rays[i])) invalid.push_back(i);
  return rays;
}

void write_rays(const std::string& path, RayFormat format, const std::vector<Ray>& rays) {
  std::string out;
  if (format == RayFormat::Binary) {
    out.append(kRayMagic, 8);
    put_le<std::uint64_t>(out, rays.size());
    for (const Ray& r : rays)
      for (float f : {r.org.x, r.org.y, r.org.z, r.dir.x, r.dir.y, r.dir.z, r.tmin, r.tmax}) put_le(out, f);
  } else {
    char buf[256];
    for (const Ray& r : rays) {
      std::snprintf(buf, sizeof buf, "%.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g\n", double(r.org.x), double(r.org.y),
                    double(r.org.z), double(r.dir.x), double(r.dir.y), double(r.dir.z), double(r.tmin), double(r.tmax));
      out += buf;
    }
  }
  write_file_atomic(path, out);
}

std::size_t run_query(const Options& o, std::ostream& log) {
  if (o.rays_file.empty()) throw UsageError("query needs --rays FILE");
  check_outputs_are_not_inputs(o);
  const RayFormat format = o.binary_rays ? RayFormat::Binary : RayFormat::Text;
  std::vector<std::size_t> invalid;
  std::vector<float> times;
  const std::vector<Ray> rays = read_rays(o.rays_file, format, invalid, o.shutter.on() ? &times : nullptr);
  if (o.shutter.on() && !o.structure_file.empty())
    throw UsageError("--shutter builds the motion-blur structure: it does not go with --structure-file");
  const Scene scene = load_scene_for(o);
  const FrameData data(scene, chosen_frame(o, scene));
  std::unique_ptr<Accel> accel;
  // --shutter: the frame's shutter ends, and its motion-blur structure; a
  // ray without a time is traced at the shutter's open (time 0).
  std::unique_ptr<ShutterFrames> shutter;
  MotionAccel* motion = nullptr;
  if (o.shutter.on()) {
    refuse_soupless(scene, "--shutter");
    shutter = std::make_unique<ShutterFrames>(o.shutter);
    shutter->load(scene, chosen_frame(o, scene), &data);
    auto m = make_motion_accel(o.structure);
    m->build_motion(shutter->open(), shutter->close(), o.build);
    motion = m.get();
    accel = std::move(m);
    times.resize(rays.size(), 0.0f);
  } else if (!o.structure_file.empty()) {
    refuse_soupless(scene, "--structure-file");
    accel = load_structure_file(o.structure_file, data.view());
  } else {
    accel = make_scene_accel(scene, o.structure);  // two levels where the scene knows its objects
    build_structure(*accel, data.view(), o.build);
  }
  // A scene of instances: each hit also names its instance (the owner of
  // its triangle, whichever structure traced it).
  const InstanceOwners instance_of = scene.instancing ? InstanceOwners(*scene.instancing) : InstanceOwners{};
  const bool with_instance = scene.instancing && !o.any_hit;
  std::vector<char> bad(rays.size(), 0);
  for (std::size_t i : invalid) bad[i] = 1;
  std::vector<Hit> hits(rays.size());
  std::vector<std::uint8_t> occluded(rays.size(), 0);
  const std::size_t chunk = 1024;
  check_interrupt(o.rays_file);
  parallel_for((rays.size() + chunk - 1) / chunk, o.render.threads, [&](std::size_t c, unsigned) {
    check_interrupt(o.rays_file);  // Ctrl-C stops a long query too (main exits 130)
    // Each run of valid rays in file order goes through the batch calls, so
    // that rays written in coherent order (camera rays, shadow rays of
    // neighbouring pixels) are traced as packets.
    const std::size_t end = std::min(rays.size(), (c + 1) * chunk);
    std::vector<Ray> copy;
    for (std::size_t i = c * chunk; i < end;) {
      if (bad[i]) { ++i; continue; }
      std::size_t j = i;
      while (j < end && !bad[j]) ++j;
      const auto n = static_cast<std::ptrdiff_t>(j - i);
      const auto at = static_cast<std::ptrdiff_t>(i);
      if (motion) {
        const std::span<const float> t(times.data() + i, j - i);
        if (o.any_hit) {
          motion->occluded_batch_at(std::span<const Ray>(rays.data() + i, j - i), t, std::span<std::uint8_t>(occluded.data() + i, j - i));
        } else {
          copy.assign(rays.begin() + at, rays.begin() + at + n);
          motion->intersect_batch_at(copy, t, std::span<Hit>(hits.data() + i, j - i));
        }
      } else if (o.any_hit) {
        accel->occluded_batch(std::span<const Ray>(rays.data() + i, j - i), std::span<std::uint8_t>(occluded.data() + i, j - i));
      } else {
        copy.assign(rays.begin() + at, rays.begin() + at + n);
        accel->intersect_batch(copy, std::span<Hit>(hits.data() + i, j - i));
      }
      i = j;
    }
  });
  std::string out;
  if (format == RayFormat::Binary) {
    out.append(with_instance ? kInstanceHitMagic : kHitMagic, 8);
    put_le<std::uint64_t>(out, rays.size());
    for (std::size_t i = 0; i < rays.size(); ++i) {
      const Hit h = o.any_hit ? Hit{occluded[i] ? 0.0f : kInfinity, occluded[i] ? 0u : kInvalidId, 0, 0} : hits[i];
      put_le(out, h.t); put_le(out, h.prim); put_le(out, h.u); put_le(out, h.v);
      if (with_instance) put_le<std::uint32_t>(out, h.valid() ? instance_of.of(h.prim) : kInvalidId);
    }
  } else {
    char buf[128];
    for (std::size_t i = 0; i < rays.size(); ++i) {
      if (o.any_hit) { out += occluded[i] ? "1\n" : "0\n"; continue; }
      if (!hits[i].valid()) { out += "miss\n"; continue; }
      if (with_instance)
        std::snprintf(buf, sizeof buf, "%.9g %u %.9g %.9g %u\n", double(hits[i].t), hits[i].prim, double(hits[i].u), double(hits[i].v),
                      instance_of.of(hits[i].prim));
      else
        std::snprintf(buf, sizeof buf, "%.9g %u %.9g %.9g\n", double(hits[i].t), hits[i].prim, double(hits[i].u), double(hits[i].v));
      out += buf;
    }
  }
  // No --hits, or "--hits -": standard output.
  if (o.hits_file.empty() || o.hits_file == "-") log.write(out.data(), static_cast<std::streamsize>(out.size()));
  else write_file_atomic(o.hits_file, out);
  // Single precision resolves a hit to a few 1e-7 of the origin's distance: a
  // ray from a million scene sizes away cannot resolve the scene's triangles.
  const BBox box = data.view().bounds();
  const float extent = max_component(box.extent());
  std::size_t far = 0, first_far = 0;
  for (std::size_t i = 0; i < rays.size() && extent > 0; ++i) {
    if (bad[i]) continue;
    const Vec3 org = rays[i].org;
    const Vec3 gap{std::max({box.lo.x - org.x, 0.0f, org.x - box.hi.x}), std::max({box.lo.y - org.y, 0.0f, org.y - box.hi.y}),
                   std::max({box.lo.z - org.z, 0.0f, org.z - box.hi.z})};
    if (max_component(gap) > 1e5f * extent && far++ == 0) first_far = i;
  }
  if (far)
    std::fprintf(stderr, "atracer: warning: %s: %zu ray(s) start more than 1e5 scene sizes from the scene, where single "
                         "precision cannot resolve its triangles (hits near their edges may be wrong); the first is ray %zu\n",
                 o.rays_file.c_str(), far, first_far);
  if (!invalid.empty())
    std::fprintf(stderr, "atracer: warning: %s: %zu ray(s) cannot be traced (non-finite values, coordinates beyond 1e12, a direction whose largest component is below 1e-3, tmin < 0 or tmin > tmax) "
                         "and are reported as misses; the first is ray %zu (counting from 0)\n", o.rays_file.c_str(),
                 invalid.size(), invalid.front());
  return rays.size();
}

void run_build(const Options& o, std::ostream& log, std::ostream& out) {
  check_outputs_are_not_inputs(o);
  o.build.validate();
  // "-o -": standard output, as "--hits -" (not a file named "-").
  const bool to_stdout = o.output_file == "-";
  // -o may name a scene file by mistake (a catalog scene's OBJ, another frame of
  // a sequence): replace only structure files, devices and FIFOs.
  std::error_code ec;
  if (!to_stdout && fs::is_regular_file(o.output_file, ec) && fs::file_size(o.output_file, ec) > 0 &&
      !starts_like_structure_file(o.output_file))
    throw Error(o.output_file, 0, "exists and is not an atracer structure file: refusing to replace it (remove it first)");
  const Scene scene = load_scene_for(o);
  refuse_soupless(scene, "atracer build");
  const FrameData data(scene, chosen_frame(o, scene));
  auto accel = make_accel(o.structure);
  if (!accel->supports_save()) {
    BlobWriter unused;
    accel->save(unused);  // the structure's own reason
  }
  const Timer timer;
  build_structure(*accel, data.view(), o.build);
  const double build_ms = timer.ms();
  if (to_stdout) {
    const std::string bytes = save_structure(*accel, data.view(), o.build);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    out.flush();
  } else {
    save_structure_file(o.output_file, *accel, data.view(), o.build);
  }
  if (!o.quiet)
    log << "atracer: built " << accel->name() << " over " << data.view().triangle_count() << " triangles in " << build_ms
        << " ms; wrote " << (to_stdout ? "standard output" : o.output_file) << "\n";
}

}  // namespace atracer
