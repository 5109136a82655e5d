// Bench's report (bench_internal.h): the Markdown tables laid out like the
// thesis's (its figures beside ours), the --animation tables, the SVG bar
// charts and the self-contained HTML page; and write_bench_report and
// bench_report_html, the page of a bench JSON file.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ostream>
#include <sstream>
#include <tuple>
#include <thread>

#include "atracer/app/bench_internal.h"
#include "atracer/simd/simd.h"
#include "atracer/util/file_io.h"

namespace atracer::bench_detail {

/// The tables (as Markdown) and the charts (SVG) of the figures held.
std::string Bench::markdown() const {
  std::ostringstream md;
  md << "# atracer bench" << (o_.animation ? " --animation" : o_.motion_blur ? " --motion-blur" : o_.scale ? " --scale" : o_.quick ? " --quick" : "") << "\n\n" << date_ << "; "
     << std::thread::hardware_concurrency() << " hardware threads; SIMD " << simd::kIsaName << "; " << o_.resolution << "x"
     << o_.resolution << "; bn 8, mlt 16;";
  if (!o_.animation)
    md << " medians of " << o_.reps << " runs after a warm-up (\"±\" is half the spread between the fastest and slowest run);";
  if (!baseline_.empty()) md << " \"(Nx)\" compares with **" << baseline_ << "** measured in the same run, above 1 = better;";
  if (o_.motion_blur) {
    motion_tables(md);
    return md.str();
  }
  if (o_.scale) {
    scale_tables(md);
    return md.str();
  }
  if (o_.animation) {
    animation_tables(md);
    two_level_tables(md);
    forest_tables(md);
    return md.str();
  }
  md << " frames per scene for tables 3.3, 3.5, 3.6: up to " << o_.frames
     << " (3.5 and 3.6: at least " << o_.reps << " renders, each frame by every structure in turn). The thesis's figures (AMD Sempron 1.4 GHz, "
     << "one thread, 2009; 'exploding-dragon' = its \"exploding dragon1\") stand beside ours where it has the scene.\n";
  for (const auto& t : kTables) table(md, t.id, std::string("Table ") + t.table + ": " + t.title);
  for (unsigned th : o_.threads) table(md, "render_threads_ms", "Table 3.10: render ms, " + std::to_string(th) + " thread(s)", th);
  for (unsigned th : o_.threads)
    table(md, "build_threads_ms", "Beyond the thesis: build ms on " + std::to_string(th) + " build thread(s)", th);
  const char* const rays[][2] = {{"primary_mrays", "primary"}, {"shadow_mrays", "shadow"}, {"ao_mrays", "ambient-occlusion (4 per hit)"},
                                 {"diffuse_mrays", "diffuse-bounce (1 per hit, closest hit)"},
                                 {"packet_mrays", "packet (camera rays in 4x4 pixel blocks, intersect_batch)"},
                                 {"packet_shadow_mrays", "packet shadow (their shadow rays, occluded_batch)"}};
  for (const auto& r : rays)
    for (unsigned th : o_.threads)
      table(md, r[0], std::string("Beyond the thesis: ") + r[1] + " rays, Mrays/s, " + std::to_string(th) + " thread(s)", th);
  grid_tables(md);
  return md.str();
}

/// One self-contained page: the tables and the charts inline.
std::string Bench::html() const {
  std::ostringstream h;
  h << "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>atracer bench</title>\n<style>body{font-family:sans-serif;"
       "margin:2em;max-width:1400px}table{border-collapse:collapse;margin:1em 0;font-size:12px}td,th{border:1px solid #ccc;"
       "padding:3px 6px;text-align:right}td:first-child,th:first-child{text-align:left}th{background:#eee}</style></head><body>\n";
  std::istringstream md(markdown());
  bool in_table = false, header = false;
  for (std::string line; std::getline(md, line);) {
    if (line.rfind('|', 0) == 0) {
      if (line.rfind("|---", 0) == 0) continue;
      if (!in_table) { h << "<table>\n"; in_table = true; header = true; }
      h << "<tr>";
      std::stringstream cells(line.substr(1));
      for (std::string c; std::getline(cells, c, '|');) {
        if (c.find_first_not_of(' ') == std::string::npos) continue;
        h << (header ? "<th>" : "<td>") << escape(c) << (header ? "</th>" : "</td>");
      }
      h << "</tr>\n";
      header = false;
      continue;
    }
    if (in_table) { h << "</table>\n"; in_table = false; }
    if (line.rfind("### ", 0) == 0) h << "<h3>" << escape(line.substr(4)) << "</h3>\n";
    else if (line.rfind("# ", 0) == 0) h << "<h1>" << escape(line.substr(2)) << "</h1>\n";
    else if (!line.empty()) h << "<p>" << escape(line) << "</p>\n";
  }
  if (in_table) h << "</table>\n";
  h << "<h2>Charts</h2>\n";
  for (const auto& [exp, svg] : charts()) h << "<div>" << svg << "</div>\n";
  h << "<script>window.addEventListener('load',function(){var n=0;document.querySelectorAll('svg.chart rect.bar')"
       ".forEach(function(r){if(r.getBBox().height>0)n++;});document.title='atracer bench: charts rendered '+n;"
       "document.body.setAttribute('data-bars',n);});</script>\n</body></html>\n";
  return h.str();
}

bool Bench::is_embree(const std::string& s) { return s.rfind("embree", 0) == 0; }

/// Per render mode and thread count: each structure's whole-animation ms
/// under each policy, Embree's three modes, and the best of each side.
void Bench::animation_tables(std::ostream& md) const {
  md << " each cell: update + render ms summed over the scene's animation (its first " << o_.animation_frames
     << " frames at most), median of " << o_.reps << " runs (one warm-up run per scene first); AO with 4 rays per hit.\n";
  std::vector<std::string> ours, embree;
  for (const Figure& f : figures_) {
    if (f.experiment != "animation_ms") continue;
    auto& side = is_embree(f.structure) ? embree : ours;
    if (std::find(side.begin(), side.end(), f.structure) == side.end()) side.push_back(f.structure);
  }
  for (const char* mode : kAnimationModes)
    for (unsigned th : o_.threads) {
      md << "\n### Animation, " << mode << ", " << th << " thread(s): update + render ms over the whole animation\n\n"
         << "| scene (frames) | structure | -fpb 1 | -fpb 4 | -fpb auto | -fpb auto --async-rebuild ready | render ms -fpb 4 / -fpb 1 |\n"
         << "|---|---|---|---|---|---|---|\n";
      for (const auto& scene : scenes_done_) {
        const std::string label = scene + " (" + std::to_string(animation_frames_.count(scene) ? animation_frames_.at(scene) : 0) + ")";
        const Figure* best_ours = nullptr;
        std::string best_ours_policy;
        for (const auto& s : ours) {
          md << "| " << label << " | " << s << " | ";
          for (const char* policy : kOurPolicies) {
            const Figure* f = find("animation_ms", scene, s, th, std::string(mode) + "/" + policy);
            md << (f ? num(f->median()) : std::string("–")) << " | ";
            if (f && (!best_ours || f->median() < best_ours->median())) { best_ours = f; best_ours_policy = policy; }
          }
          const Figure* r1 = find("animation_render_ms", scene, s, th, std::string(mode) + "/1");
          const Figure* r4 = find("animation_render_ms", scene, s, th, std::string(mode) + "/4");
          md << (r1 && r4 ? num(r4->median() / r1->median()) + "x" : std::string("–")) << " |\n";
        }
        const Figure* best_embree = nullptr;
        std::string embree_cells;
        for (const auto& s : embree)
          for (const char* policy : {"1", "refit"}) {
            const Figure* f = find("animation_ms", scene, s, th, std::string(mode) + "/" + policy);
            if (!f) continue;
            embree_cells += s + (std::string(policy) == "refit" ? " refit " : " -fpb 1 ") + num(f->median()) + "; ";
            if (!best_embree || f->median() < best_embree->median()) best_embree = f;
          }
        if (!embree_cells.empty()) md << "| " << label << " | Embree: " << embree_cells << " | | | | | |\n";
        if (best_ours && best_embree)
          md << "| " << label << " | **best: " << best_ours->structure << " -fpb " << (best_ours_policy == "async" ? "auto --async-rebuild ready" : best_ours_policy) << " " << num(best_ours->median())
             << " against Embree's best, " << best_embree->structure
             << (best_embree->param.substr(best_embree->param.find('/') + 1) == "refit" ? " refit" : " -fpb 1")
             << " " << num(best_embree->median()) << ": " << num(best_embree->median() / best_ours->median()) << "x** | | | | | |\n";
      }
    }
}

void Bench::two_level_tables(std::ostream& md) const {
  std::vector<std::string> scenes;  // those measured flattened too
  for (const Figure& f : figures_)
    if (f.experiment == "animation_ms" && f.param.ends_with("/flat") && std::find(scenes.begin(), scenes.end(), f.scene) == scenes.end())
      scenes.push_back(f.scene);
  if (scenes.empty()) return;
  for (const char* mode : kAnimationModes)
    for (unsigned th : o_.threads) {
      md << "\n### Two-level scenes, " << mode << ", " << th << " thread(s): each side's best run (structure and -fpb), "
         << "ms summed over the animation\n\n| scene (frames) | run | update ms | render ms | total ms | structure MB | total over "
            "ours, two levels |\n|---|---|---|---|---|---|---|\n";
      for (const std::string& scene : scenes) {
        const std::string label = scene + " (" + std::to_string(animation_frames_.count(scene) ? animation_frames_.at(scene) : 0) + ")";
        // The best total of one side: ours or Embree's, two levels or flattened.
        auto best = [&](bool embree, bool flattened) {
          const Figure* out = nullptr;
          for (const Figure& f : figures_) {
            if (f.experiment != "animation_ms" || f.scene != scene || f.threads != th || is_embree(f.structure) != embree) continue;
            if (!f.param.starts_with(std::string(mode) + "/") || f.param.ends_with("/flat") != flattened) continue;
            if (!out || f.median() < out->median()) out = &f;
          }
          return out;
        };
        const Figure* ours = best(false, false);
        for (const auto& [embree, flattened, what] : {std::tuple{false, false, "ours, two levels"}, std::tuple{false, true, "ours, flattened"},
                                                      std::tuple{true, false, "Embree, two levels"}, std::tuple{true, true, "Embree, flattened"}}) {
          const Figure* f = best(embree, flattened);
          if (!f) continue;
          const Figure* u = find("animation_update_ms", scene, f->structure, th, f->param);
          const Figure* r = find("animation_render_ms", scene, f->structure, th, f->param);
          const Figure* b = find("animation_bytes", scene, f->structure, th, f->param);
          const std::string policy = f->param.substr(f->param.find('/') + 1);
          md << "| " << label << " | " << what << ": " << f->structure << " -fpb " << policy.substr(0, policy.find('/')) << " | "
             << (u ? num(u->median()) : "–") << " | " << (r ? num(r->median()) : "–") << " | " << num(f->median()) << " | "
             << (b ? num(b->median() / 1e6) : "–") << " | " << (ours ? num(f->median() / ours->median()) + "x" : "–") << " |\n";
        }
      }
    }
}

void Bench::forest_tables(std::ostream& md) const {
  // The median over the runs of each run's updates after its first frame.
  auto later_median = [](const Figure& all, const Figure& first) {
    Figure later = all;
    for (std::size_t i = 0; i < later.reps.size() && i < first.reps.size(); ++i) later.reps[i] -= first.reps[i];
    return later.median();
  };
  std::vector<std::string> scenes;
  for (const Figure& f : figures_)
    if (f.experiment == "animation_mrays" && std::find(scenes.begin(), scenes.end(), f.scene) == scenes.end()) scenes.push_back(f.scene);
  for (const std::string& scene : scenes) {
    const std::string frames = std::to_string(animation_frames_.count(scene) ? animation_frames_.at(scene) : 0);
    md << "\n### " << scene << " (" << triangles_.at(scene) << " triangles, " << frames << " frames): a scene of instances alone, "
       << "through its two levels\n\n| mode | threads | structure -fpb | first build ms | later updates ms | render ms | Mrays/s | "
          "over Embree's best | structure MB |\n|---|---|---|---|---|---|---|---|---|\n";
    for (const char* mode : kAnimationModes)
      for (unsigned th : o_.threads) {
        double embree_best = 0;
        for (const Figure& f : figures_)
          if (f.experiment == "animation_mrays" && f.scene == scene && f.threads == th && is_embree(f.structure) &&
              f.param.starts_with(std::string(mode) + "/"))
            embree_best = std::max(embree_best, f.median());
        for (const Figure& f : figures_) {
          if (f.experiment != "animation_mrays" || f.scene != scene || f.threads != th || !f.param.starts_with(std::string(mode) + "/"))
            continue;
          const Figure* first = find("animation_first_update_ms", scene, f.structure, th, f.param);
          const Figure* update = find("animation_update_ms", scene, f.structure, th, f.param);
          const Figure* render = find("animation_render_ms", scene, f.structure, th, f.param);
          const Figure* bytes = find("animation_bytes", scene, f.structure, th, f.param);
          const std::string policy = f.param.substr(f.param.find('/') + 1);
          md << "| " << mode << " | " << th << " | " << f.structure << " -fpb " << policy << " | " << (first ? num(first->median()) : "–")
             << " | " << (update && first ? num(later_median(*update, *first)) : "–") << " | " << (render ? num(render->median()) : "–")
             << " | " << num(f.median()) << " | " << (embree_best > 0 ? num(f.median() / embree_best) + "x" : "–") << " | "
             << (bytes ? num(bytes->median() / 1e6) : "–") << " |\n";
        }
      }
  }
}

std::string Bench::num(double v) {
  char buf[64];
  if (std::isnan(v)) return "–";
  if (std::fabs(v) >= 100) std::snprintf(buf, sizeof buf, "%.0f", v);
  else if (std::fabs(v) >= 10) std::snprintf(buf, sizeof buf, "%.1f", v);
  else std::snprintf(buf, sizeof buf, "%.2f", v);
  return buf;
}

std::string Bench::cell(const Figure* f) const {
  if (!f) return "–";
  std::string s = num(f->median());
  if (f->reps.size() > 1) s += " ±" + num(f->spread() / 2);
  const double r = ratio(*f);
  if (!std::isnan(r)) s += " (" + num(r) + "x)";
  return s;
}

void Bench::table(std::ostream& md, const std::string& exp, const std::string& title, unsigned threads) const {
  md << "\n### " << title << "\n\n| scene | ";
  for (const auto& s : structures_) md << s << " | ";
  md << "thesis: BVH | SBVH | BIH | SBIH | SBIH2 |\n|---|";
  for (std::size_t i = 0; i < structures_.size() + 5; ++i) md << "---|";
  md << "\n";
  for (const auto& scene : scenes_done_) {
    md << "| " << scene << " (" << triangles_.at(scene) << " tris) | ";
    for (const auto& s : structures_) {
      const Figure* f = find(exp, scene, s, threads);
      md << (exp == "refit_ms" && !f ? std::string("rebuild") : cell(f)) << " | ";
    }
    const ThesisRow* t = nullptr;
    for (const auto& row : kThesis)
      if (exp == row.experiment && scene == row.scene) t = &row;
    for (int k = 0; k < 5; ++k) md << (t ? num(t->v[k]) : "–") << " | ";
    md << "\n";
  }
}

/// The HTML report of a bench JSON file.
void Bench::write_report(const std::string& json_path, const std::string& html_path, std::ostream& log) {
  const Bench b = from_json(json_path, log);
  write_file_atomic(html_path, b.html());
}

void Bench::grid_tables(std::ostream& md) const {
  for (const char* exp : {"grid_build_ms", "grid_render_ms"}) {
    std::string scene;
    for (const Figure& f : figures_) if (f.experiment == exp) scene = f.scene;
    if (scene.empty()) continue;
    md << "\n### Table " << (std::string(exp) == "grid_build_ms" ? "3.8: build" : "3.9: render") << " ms of "
       << o_.grid_structure << " on " << scene << "; rows: bins, columns: max leaf triangles\n\n| bins | ";
    for (unsigned m : o_.grid_mlt) md << m << " | ";
    md << "\n|---|";
    for (std::size_t i = 0; i < o_.grid_mlt.size(); ++i) md << "---|";
    md << "\n";
    for (unsigned b : o_.grid_bins) {
      md << "| " << b << " | ";
      for (unsigned m : o_.grid_mlt) {
        const Figure* f = find(exp, scene, o_.grid_structure, 1, std::to_string(b) + "x" + std::to_string(m));
        md << (f ? num(f->median()) : "–") << " | ";
      }
      md << "\n";
    }
  }
}

/// One grouped bar chart per thesis table: a group per scene, a bar per structure.
std::vector<std::pair<std::string, std::string>> Bench::charts() const {
  std::vector<std::pair<std::string, std::string>> out;
  if (o_.scale) {
    if (std::string svg = scale_chart(); !svg.empty()) out.emplace_back("ns-per-triangle", std::move(svg));
    return out;
  }
  const char* const colours[] = {"#4e79a7", "#f28e2b", "#e15759", "#76b7b2", "#59a14f", "#edc948", "#b07aa1", "#ff9da7", "#9c755f"};
  std::vector<std::pair<std::string, std::string>> charts;
  for (const auto& t : kTables) charts.emplace_back(t.id, std::string("Table ") + t.table + ": " + t.title);
  charts.emplace_back("primary_mrays", "Primary rays, Mrays/s (1 thread)");
  charts.emplace_back("ao_mrays", "Ambient-occlusion rays, Mrays/s (1 thread)");
  for (const auto& [exp, title] : charts) {
    double vmax = 0;
    for (const Figure& f : figures_) if (f.experiment == exp && f.threads == 1) vmax = std::max(vmax, f.median());
    if (!(vmax > 0)) continue;
    const int bar = 14, gap = 24, left = 60, top = 40, height = 220;
    const int group = static_cast<int>(structures_.size()) * bar + gap;
    const int width = left + group * static_cast<int>(scenes_done_.size()) + 160;
    std::ostringstream s;
    s << "<svg xmlns=\"http://www.w3.org/2000/svg\" class=\"chart\" width=\"" << width << "\" height=\"" << top + height + 60
      << "\" font-family=\"sans-serif\" font-size=\"11\">\n<text x=\"" << left << "\" y=\"20\" font-size=\"14\">" << title << "</text>\n"
      << "<line x1=\"" << left << "\" y1=\"" << top + height << "\" x2=\"" << width - 160 << "\" y2=\"" << top + height << "\" stroke=\"#333\"/>\n"
      << "<text x=\"5\" y=\"" << top + 10 << "\">" << num(vmax) << "</text>\n";
    for (std::size_t g = 0; g < scenes_done_.size(); ++g) {
      const int x0 = left + static_cast<int>(g) * group;
      s << "<text x=\"" << x0 << "\" y=\"" << top + height + 15 << "\">" << escape(scenes_done_[g]) << "</text>\n";
      for (std::size_t k = 0; k < structures_.size(); ++k) {
        const Figure* f = find(exp, scenes_done_[g], structures_[k]);
        if (!f) continue;
        const int h = static_cast<int>(std::lround(f->median() / vmax * height));
        s << "<rect class=\"bar\" x=\"" << x0 + static_cast<int>(k) * bar << "\" y=\"" << top + height - h << "\" width=\"" << bar - 2
          << "\" height=\"" << h << "\" fill=\"" << colours[k % 9] << "\"><title>" << escape(structures_[k]) << ": " << num(f->median()) << " "
          << escape(f->unit) << "</title></rect>\n";
      }
    }
    for (std::size_t k = 0; k < structures_.size(); ++k)
      s << "<rect x=\"" << width - 150 << "\" y=\"" << top + 14 * static_cast<int>(k) << "\" width=\"10\" height=\"10\" fill=\""
        << colours[k % 9] << "\"/><text x=\"" << width - 135 << "\" y=\"" << top + 9 + 14 * static_cast<int>(k) << "\">"
        << escape(structures_[k]) << "</text>\n";  // names come from a JSON file: escaped everywhere
    s << "</svg>\n";
    out.emplace_back(exp, s.str());
  }
  return out;
}

std::string Bench::escape(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '<') o += "&lt;";
    else if (c == '>') o += "&gt;";
    else if (c == '&') o += "&amp;";
    else if (c == '"') o += "&quot;";
    else if (c == '\'') o += "&#39;";
    else if (c != '*') o += c;
  }
  return o;
}

}  // namespace atracer::bench_detail

namespace atracer {

void write_bench_report(const std::string& json_path, const std::string& html_path, std::ostream& log) {
  bench_detail::Bench::write_report(json_path, html_path, log);
}

std::string bench_report_html(const std::string& json_text, const std::string& source, std::ostream& log) {
  return bench_detail::Bench::from_json_text(json_text, source, log).html();
}

}  // namespace atracer
