// `atracer bench --scale` (issue 46): each scene's mesh subdivided in the
// bench to each of --scale-sizes triangles, and per size, structure and
// thread count: the cold build (a fresh structure's), the median rebuild and
// its ns per triangle, the build's peak resident memory and primary
// Mrays/s, against Embree in the same run; and an SVG plot of ns per
// triangle against the triangle count.
#include <malloc.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <ostream>
#include <sstream>
#include <string>
#include <unordered_map>

#include "atracer/accel/accel.h"
#include "atracer/app/bench_internal.h"
#include "atracer/scene/catalog.h"
#include "atracer/scene/instancing.h"
#include "atracer/util/error.h"

namespace atracer::bench_detail {

namespace {

/// An indexed mesh: positions and three indices a triangle.
struct Mesh {
  std::vector<Vec3> positions;
  std::vector<std::uint32_t> indices;
  std::size_t triangles() const { return indices.size() / 3; }
};

/// Each triangle split into four at its edges' midpoints (shared between
/// the two triangles of an edge), child triangles in their parent's order.
Mesh subdivide(const Mesh& in) {
  Mesh out;
  out.positions = in.positions;
  out.positions.reserve(in.positions.size() + in.indices.size() / 2 + 16);
  out.indices.reserve(in.indices.size() * 4);
  std::unordered_map<std::uint64_t, std::uint32_t> mid;
  mid.reserve(in.indices.size() / 2 + 16);
  auto midpoint = [&](std::uint32_t a, std::uint32_t b) {
    const std::uint64_t key = a < b ? (std::uint64_t{a} << 32) | b : (std::uint64_t{b} << 32) | a;
    const auto [it, fresh] = mid.try_emplace(key, static_cast<std::uint32_t>(out.positions.size()));
    if (fresh) out.positions.push_back((in.positions[a] + in.positions[b]) * 0.5f);
    return it->second;
  };
  for (std::size_t t = 0; t < in.triangles(); ++t) {
    const std::uint32_t a = in.indices[3 * t], b = in.indices[3 * t + 1], c = in.indices[3 * t + 2];
    const std::uint32_t ab = midpoint(a, b), bc = midpoint(b, c), ca = midpoint(c, a);
    for (const std::uint32_t v : {a, ab, ca, ab, b, bc, ca, bc, c, ab, bc, ca}) out.indices.push_back(v);
  }
  if (out.positions.size() > 0xffffffffu) throw Error("bench --scale: more than 2^32 vertices");
  return out;
}

/// A scene of `mesh`'s first `n` triangles (subdivided until it has as
/// many) and only the vertices they use, in the order they first use them,
/// with `base`'s camera and light. (With every vertex of the larger mesh,
/// the marbles at 1M triangles carried 1.4M vertices: a soup to the
/// builders, which then keep a copy of every triangle, 36 MB of the peak.)
Scene scaled_scene(const Scene& base, Mesh& mesh, std::size_t n, const std::string& name) {
  while (mesh.triangles() < n) mesh = subdivide(mesh);
  Scene s;
  s.name = name;
  std::vector<std::uint32_t> remap(mesh.positions.size(), kInvalidId);
  std::vector<Vec3> positions;
  s.indices.resize(3 * n);
  for (std::size_t i = 0; i < 3 * n; ++i) {
    std::uint32_t& to = remap[mesh.indices[i]];
    if (to == kInvalidId) {
      to = static_cast<std::uint32_t>(positions.size());
      positions.push_back(mesh.positions[mesh.indices[i]]);
    }
    s.indices[i] = to;
  }
  s.vertex_count = positions.size();
  s.material_ids.assign(n, 0);
  s.materials.emplace_back();
  s.frames = StoredFrames::one(std::move(positions));
  s.camera = base.camera;
  s.light = base.light;
  s.has_camera = s.has_light = true;
  return s;
}

/// A /proc/self/status field in bytes (VmRSS, VmHWM), 0 where unreadable.
double status_bytes(const char* field) {
  std::ifstream in("/proc/self/status");
  std::string line;
  const std::string want = std::string(field) + ":";
  while (std::getline(in, line))
    if (line.rfind(want, 0) == 0) return std::atof(line.c_str() + want.size()) * 1024.0;  // "NNN kB"
  return 0;
}

/// Resets the peak resident size (VmHWM) to the current one; false where the kernel does not let it.
bool reset_peak_rss() {
  std::ofstream out("/proc/self/clear_refs");
  out << "5";
  out.flush();
  return static_cast<bool>(out);
}

std::string count_label(std::size_t n) {
  char buf[32];
  if (n >= 1000000 && n % 100000 == 0) std::snprintf(buf, sizeof buf, "%gM", static_cast<double>(n) / 1e6);
  else if (n >= 1000 && n % 100 == 0) std::snprintf(buf, sizeof buf, "%gk", static_cast<double>(n) / 1e3);
  else std::snprintf(buf, sizeof buf, "%zu", n);
  return buf;
}

}  // namespace

void Bench::scale(const std::string& root) {
  // One step a scene, size, thread count and structure.
  const std::size_t per_scene = o_.scale_sizes.size() * o_.threads.size() * structures_.size();
  total_steps_ = o_.scenes.size() * per_scene + 1;
  for (const auto& name : o_.scenes) {
    Scene base;
    try {
      base = Catalog::builtin().load(name, root);
    } catch (const std::exception& e) {
      log_ << "bench: skipping scene " << name << ": " << e.what() << "\n";
      steps_ += per_scene;
      continue;
    }
    if (base.instancing && base.instancing->soupless) {
      log_ << "bench: skipping scene " << name << ": --scale subdivides a soup, and a scene of instances alone has none\n";
      steps_ += per_scene;
      continue;
    }
    const FrameData f0(base, 0);
    Mesh mesh{{f0.view().positions.begin(), f0.view().positions.end()}, base.indices};
    scenes_done_.push_back(name);
    triangles_[name] = base.triangle_count();
    for (const std::size_t n : o_.scale_sizes) {
      const Scene scene = scaled_scene(base, mesh, n, name);
      const FrameData frame(scene, 0);
      const SceneView view = frame.view();
      const std::string param = count_label(n);
      std::vector<Ray> primary;  // a camera ray through every pixel's centre
      const PinholeCamera cam(scene.camera, o_.resolution, o_.resolution);
      for (unsigned y = 0; y < o_.resolution; ++y)
        for (unsigned x = 0; x < o_.resolution; ++x) primary.push_back(cam.ray(static_cast<float>(x) + 0.5f, static_cast<float>(y) + 0.5f));
      for (unsigned th : o_.threads)
        for (const auto& s : structures_) {
          progress(name, s, param + " triangles, " + std::to_string(th) + " thread(s)");
          ++steps_;
          try {
            (void)make_accel(s);
          } catch (const Error& e) {
            log_ << "bench: skipping " << s << ": " << e.what() << "\n";
            continue;
          }
          // The cold build: a fresh structure's first, the memory the last
          // one freed handed back first (malloc_trim), its peak resident
          // memory over what was resident before it.
          Figure& cold = figure("scale_cold_build_ms", name, s, "ms", th, param);
          Figure& peak = figure("scale_peak_rss_mb", name, s, "MB", th, param);
          for (unsigned r = 0; r < o_.reps; ++r) {
            std::unique_ptr<Accel> fresh = make_accel(s);
            malloc_trim(0);
            const bool resettable = reset_peak_rss();
            const double before = status_bytes("VmRSS");
            const Timer t;
            build_structure(*fresh, view, config(th));
            cold.reps.push_back(t.ms());
            if (resettable) peak.reps.push_back((status_bytes("VmHWM") - before) / 1e6);
          }
          // Rebuilds of one structure, and its rays.
          std::unique_ptr<Accel> a = make_accel(s);
          Figure& warm = figure("scale_build_ms", name, s, "ms", th, param);
          repeat(warm, [&] { const Timer t; build_structure(*a, view, config(th)); return t.ms(); });
          Figure& per = figure("scale_ns_per_triangle", name, s, "ns", th, param);
          for (const double ms : warm.reps) per.reps.push_back(ms * 1e6 / static_cast<double>(n));
          const RenderContext ctx(*a, scene, view, scene.camera);
          Figure& rays = figure("scale_primary_mrays", name, s, "Mrays/s", th, param);
          repeat(rays, [&] { return rate(ctx, primary, Mode::Closest, th); });
        }
    }
  }
}

void Bench::scale_tables(std::ostream& md) const {
  md << " each scene's mesh subdivided at its edges' midpoints until it has the size's triangles, the first of them kept, with the vertices they use; "
        "cold: a fresh structure's build (what the last one freed handed back first); build: rebuilds of one structure; "
        "peak RSS: the build's peak resident memory over what was resident before it; primary: camera rays, closest hit.\n";
  std::vector<std::string> cols;
  for (const Figure& f : figures_)
    if (f.experiment == "scale_build_ms" && std::find(cols.begin(), cols.end(), f.structure) == cols.end()) cols.push_back(f.structure);
  const char* const kinds[][2] = {{"scale_cold_build_ms", "cold build ms"},
                                  {"scale_build_ms", "build ms (median of rebuilds)"},
                                  {"scale_ns_per_triangle", "build ns per triangle"},
                                  {"scale_peak_rss_mb", "peak RSS MB"},
                                  {"scale_primary_mrays", "primary Mrays/s"}};
  for (const auto& scene : scenes_done_)
    for (unsigned th : o_.threads)
      for (const auto& [exp, title] : kinds) {
        md << "\n### Scale, " << scene << ", " << title << ", " << th << " thread(s)\n\n| triangles | ";
        for (const auto& s : cols) md << s << " | ";
        md << "\n|---|";
        for (std::size_t i = 0; i < cols.size(); ++i) md << "---|";
        md << "\n";
        for (const std::size_t n : o_.scale_sizes) {
          md << "| " << count_label(n) << " | ";
          for (const auto& s : cols) md << cell(find(exp, scene, s, th, count_label(n))) << " | ";
          md << "\n";
        }
      }
}

std::string Bench::scale_chart() const {
  // ns per triangle (1 thread) against log10 of the triangle count, a line per scene and structure.
  struct Line {
    std::string label;
    std::vector<std::pair<double, double>> points;
  };
  std::vector<Line> lines;
  double ymax = 0, xmin = 1e300, xmax = 0;
  for (const auto& scene : scenes_done_)
    for (const auto& s : structures_) {
      Line l{scene + " " + s, {}};
      for (const std::size_t n : o_.scale_sizes)
        if (const Figure* f = find("scale_ns_per_triangle", scene, s, 1, count_label(n)); f && f->median() > 0) {
          l.points.emplace_back(std::log10(static_cast<double>(n)), f->median());
          ymax = std::max(ymax, f->median());
          xmin = std::min(xmin, std::log10(static_cast<double>(n)));
          xmax = std::max(xmax, std::log10(static_cast<double>(n)));
        }
      if (!l.points.empty()) lines.push_back(std::move(l));
    }
  if (lines.empty() || !(ymax > 0)) return "";
  if (!(xmax > xmin)) xmax = xmin + 1;
  const char* const colours[] = {"#4e79a7", "#f28e2b", "#e15759", "#76b7b2", "#59a14f", "#edc948", "#b07aa1", "#ff9da7", "#9c755f"};
  const double left = 60, top = 40, width = 520, height = 260;
  auto px = [&](double x) { return left + (x - xmin) / (xmax - xmin) * width; };
  auto py = [&](double y) { return top + height - y / (ymax * 1.1) * height; };
  std::ostringstream s;
  s << "<svg xmlns=\"http://www.w3.org/2000/svg\" class=\"chart\" width=\"" << left + width + 200 << "\" height=\"" << top + height + 50
    << "\" font-family=\"sans-serif\" font-size=\"11\">\n<text x=\"" << left << "\" y=\"20\" font-size=\"14\">"
    << "Build ns per triangle against triangles (1 thread, median of rebuilds)</text>\n"
    << "<line x1=\"" << left << "\" y1=\"" << top + height << "\" x2=\"" << left + width << "\" y2=\"" << top + height << "\" stroke=\"#333\"/>\n"
    << "<line x1=\"" << left << "\" y1=\"" << top << "\" x2=\"" << left << "\" y2=\"" << top + height << "\" stroke=\"#333\"/>\n";
  for (const std::size_t n : o_.scale_sizes) {
    const double x = px(std::log10(static_cast<double>(n)));
    s << "<text x=\"" << x << "\" y=\"" << top + height + 16 << "\" text-anchor=\"middle\">" << count_label(n) << "</text>\n";
  }
  for (int k = 0; k <= 4; ++k) {
    const double y = ymax * 1.1 * k / 4;
    s << "<text x=\"" << left - 6 << "\" y=\"" << py(y) + 4 << "\" text-anchor=\"end\">" << num(y) << "</text>\n";
  }
  for (std::size_t i = 0; i < lines.size(); ++i) {
    const char* c = colours[i % std::size(colours)];
    s << "<polyline class=\"line\" fill=\"none\" stroke=\"" << c << "\" stroke-width=\"2\" points=\"";
    for (const auto& [x, y] : lines[i].points) s << px(x) << "," << py(y) << " ";
    s << "\"/>\n";
    for (const auto& [x, y] : lines[i].points) s << "<circle cx=\"" << px(x) << "\" cy=\"" << py(y) << "\" r=\"3\" fill=\"" << c << "\"/>\n";
    s << "<text x=\"" << left + width + 12 << "\" y=\"" << top + 14 * static_cast<double>(i) + 10 << "\" fill=\"" << c << "\">"
      << escape(lines[i].label) << "</text>\n";
  }
  s << "</svg>\n";
  return s.str();
}

}  // namespace atracer::bench_detail
