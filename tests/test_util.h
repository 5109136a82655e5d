#pragma once
// Helpers shared by the tests: the shared scene folder, scenes from triangle
// lists, and temporary folders.
#include <gtest/gtest.h>

#include <sys/wait.h>

#include <cstdio>
#include <filesystem>
#include <functional>
#include <fstream>
#include <sstream>
#include <string>

#include "atracer/app/options.h"
#include "atracer/scene/scene.h"
#include "atracer/util/error.h"

namespace atracer::test {

/// Whether this build runs under ASan or TSan (GCC defines __SANITIZE_*;
/// clang answers __has_feature). Sanitized code runs 5-20x slower, so the
/// heaviest tests run the same code paths on smaller inputs there.
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
inline constexpr bool kSanitized = true;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer)
inline constexpr bool kSanitized = true;
#else
inline constexpr bool kSanitized = false;
#endif
#else
inline constexpr bool kSanitized = false;
#endif

/// n, or n / divisor in a sanitizer build.
inline std::size_t sanitized_scale(std::size_t n, std::size_t divisor = 10) { return kSanitized ? n / divisor : n; }

/// A structure name as a GoogleTest parameter name ("embree-low" -> "embree_low").
inline std::string structure_param_name(const ::testing::TestParamInfo<std::string>& p) {
  std::string s = p.param;
  for (char& c : s)
    if (c == '-') c = '_';
  return s;
}

inline std::string shared_scenes() { return ATRACER_SHARED_SCENES; }
inline bool have_shared_scenes() { return std::filesystem::is_directory(shared_scenes()); }

#define ATRACER_REQUIRE_SHARED_SCENES()                                                          \
  do {                                                                                           \
    if (!::atracer::test::have_shared_scenes())                                                  \
      GTEST_SKIP() << "shared scene folder " << ::atracer::test::shared_scenes() << " is absent"; \
  } while (0)

/// A scene's triangles at frame 0, in id order (the inverse of scene_from_triangles).
inline std::vector<Triangle> scene_triangles(const Scene& scene) {
  const FrameData f(scene, 0);
  std::vector<Triangle> tris;
  for (std::size_t i = 0; i < f.view().triangle_count(); ++i) tris.push_back(f.view().triangle(i));
  return tris;
}

/// A one-frame scene from a triangle soup (each triangle its own vertices).
inline Scene scene_from_triangles(const std::vector<Triangle>& tris, const std::string& name = "test") {
  Scene s;
  s.name = name;
  std::vector<Vec3> pos;
  for (const Triangle& t : tris) { pos.push_back(t.p0); pos.push_back(t.p1); pos.push_back(t.p2); }
  s.vertex_count = pos.size();
  for (std::uint32_t i = 0; i < pos.size(); ++i) s.indices.push_back(i);
  s.material_ids.assign(tris.size(), 0);
  s.materials.emplace_back();
  s.frames = std::make_shared<StoredFrames>(std::vector<std::vector<Vec3>>{pos});
  ensure_camera_and_light(s);
  return s;
}

/// A fresh, empty folder under the build tree for one test.
inline std::string temp_dir(const std::string& name) {
  const auto p = std::filesystem::path(ATRACER_TEST_TMP) / name;
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p);
  return p.string();
}

/// Runs fn and requires an Error whose message holds every fragment.
inline void expect_error(const std::function<void()>& fn, const std::vector<std::string>& fragments) {
  try {
    fn();
    ADD_FAILURE() << "no error thrown";
  } catch (const Error& e) {
    for (const auto& f : fragments)
      EXPECT_NE(std::string(e.what()).find(f), std::string::npos) << "'" << f << "' not in: " << e.what();
  }
}

/// Runs a shell command, capturing stdout and stderr together; returns the exit status.
inline int run_command(const std::string& cmd, std::string* output = nullptr) {
  FILE* p = popen((cmd + " 2>&1").c_str(), "r");
  std::string out;
  char buf[4096];
  while (p && fgets(buf, sizeof buf, p)) out += buf;
  const int status = p ? pclose(p) : -1;
  if (output) *output = out;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

/// The whole file (empty when it cannot be read).
inline std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

/// Options from a command line split at spaces (parse_options of its words).
inline Options parse(const std::string& line) {
  std::istringstream in(line);
  std::vector<std::string> args;
  for (std::string w; in >> w;) args.push_back(w);
  return parse_options(args);
}

/// The file's lines, without their newlines.
inline std::vector<std::string> file_lines(const std::string& path) {
  std::istringstream in(read_text(path));
  std::vector<std::string> out;
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

/// Field k of every CSV row after the header (no quoted commas).
inline std::vector<std::string> csv_column(const std::vector<std::string>& rows, std::size_t k) {
  std::vector<std::string> out;
  for (std::size_t i = 1; i < rows.size(); ++i) {
    std::istringstream in(rows[i]);
    std::string f;
    for (std::size_t j = 0; j <= k; ++j) std::getline(in, f, ',');
    out.push_back(f);
  }
  return out;
}

inline void write_text(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
}

}  // namespace atracer::test
