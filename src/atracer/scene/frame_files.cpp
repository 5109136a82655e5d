// Frame files of a sequence (frame_files.h): printf patterns, globs and
// folders, in natural order.
#include "atracer/scene/frame_files.h"

#include <glob.h>

#include <algorithm>
#include <filesystem>

#include "atracer/util/error.h"
#include "atracer/util/file_io.h"
#include "atracer/util/fs.h"

namespace fs = std::filesystem;

namespace atracer {

std::optional<FramePattern> FramePattern::parse(const std::string& spec) {
  const std::size_t pct = spec.find('%');
  if (pct == std::string::npos || spec.find('%', pct + 1) != std::string::npos) return std::nullopt;
  std::size_t i = pct + 1;
  FramePattern p;
  if (i < spec.size() && spec[i] == '0') { p.zero_pad = true; ++i; }
  const std::size_t digits = i;
  while (i < spec.size() && i - digits < 2 && spec[i] >= '0' && spec[i] <= '9') p.width = p.width * 10 + static_cast<unsigned>(spec[i++] - '0');
  if (i >= spec.size() || spec[i] != 'd') return std::nullopt;
  p.prefix = spec.substr(0, pct);
  p.suffix = spec.substr(i + 1);
  return p;
}

std::string FramePattern::name(std::size_t frame) const {
  std::string n = std::to_string(frame);
  if (n.size() < width) n.insert(0, width - n.size(), zero_pad ? '0' : ' ');
  return prefix + n + suffix;
}

namespace {
/// "frame_2" before "frame_10": runs of digits compare by value (then by length, so 02 and 2 stay apart).
bool natural_less(const std::string& a, const std::string& b) {
  std::size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    const bool da = a[i] >= '0' && a[i] <= '9', db = b[j] >= '0' && b[j] <= '9';
    if (da && db) {
      std::size_t ie = i, je = j;
      while (ie < a.size() && a[ie] >= '0' && a[ie] <= '9') ++ie;
      while (je < b.size() && b[je] >= '0' && b[je] <= '9') ++je;
      std::size_t iz = i, jz = j;  // skip leading zeros for the value comparison
      while (iz + 1 < ie && a[iz] == '0') ++iz;
      while (jz + 1 < je && b[jz] == '0') ++jz;
      const std::string_view na(a.data() + iz, ie - iz), nb(b.data() + jz, je - jz);
      if (na.size() != nb.size()) return na.size() < nb.size();
      if (na != nb) return na < nb;
      if (ie - i != je - j) return ie - i < je - j;
      i = ie;
      j = je;
    } else {
      if (a[i] != b[j]) return a[i] < b[j];
      ++i;
      ++j;
    }
  }
  return a.size() - i < b.size() - j;
}
}  // namespace

std::vector<std::string> expand_frame_files(const std::string& spec, const std::string& extension) {
  if (spec.empty()) throw Error("an empty path names no scene file");
  std::vector<std::string> out;
  // A path holding exactly one integer conversion (%d, %4d, %04d) and no other '%' is a
  // frame pattern, unless a file of that very name exists; any other '%' is part of a
  // literal name (100%.obj). The pattern is never given to printf.
  if (const std::optional<FramePattern> pattern = FramePattern::parse(spec); pattern && !path_exists(spec)) {
    const std::size_t start = path_exists(pattern->name(0)) ? 0 : 1;
    for (std::size_t i = start; path_exists(pattern->name(i)); ++i) out.push_back(pattern->name(i));
    if (out.empty()) throw Error(spec, 0, "no file matches this frame pattern (tried numbers from 0 and 1)");
    return out;
  }
  // A name with glob characters that exists as it is (a[1].obj) is that file.
  if (spec.find_first_of("*?[") != std::string::npos && !path_exists(spec)) {
    glob_t g{};
    const int rc = glob(spec.c_str(), 0, nullptr, &g);
    for (std::size_t i = 0; rc == 0 && i < g.gl_pathc; ++i) out.emplace_back(g.gl_pathv[i]);
    globfree(&g);
    if (out.empty()) throw Error(spec, 0, "no file matches this glob");
    std::sort(out.begin(), out.end(), natural_less);  // frame_2 before frame_10
    return out;
  }
  std::error_code ec;
  if (fs::is_directory(spec, ec)) {
    for (auto it = fs::directory_iterator(spec, ec); !ec && it != fs::directory_iterator(); it.increment(ec))
      if (it->is_regular_file(ec) && it->path().extension() == extension) out.push_back(it->path().string());
    if (ec) throw Error(spec, 0, "cannot list the directory: " + ec.message());
    if (out.empty()) throw Error(spec, 0, "the directory holds no " + extension + " files");
    std::sort(out.begin(), out.end(), natural_less);  // frame_2 before frame_10
    return out;
  }
  if (!fs::exists(spec, ec)) throw Error(spec, 0, "no such file or directory");
  if (!is_regular_file_path(spec)) throw Error(spec, 0, "is " + describe_path_type(spec) + ", not a scene file");
  return {spec};
}

}  // namespace atracer
