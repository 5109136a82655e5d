// Resource limits: pathological inputs for the builders finish in bounded
// time and memory with correct answers; inputs too big for the machine fail
// with a message before anything is allocated.
#include <gtest/gtest.h>

#include <cstdlib>

#include "atracer/accel/accel.h"
#include "atracer/scene/catalog.h"
#include "atracer/scene/procedural.h"
#include "atracer/scene/streamed_frames.h"
#include "atracer/util/memory.h"
#include "atracer/util/timer.h"
#include "test_util.h"

namespace atracer::test {
namespace {

/// n triangles over three shared vertices: n copies of one triangle (or, with
/// all three vertices equal, n triangles on one point).
SceneView stacked(std::vector<Vec3>& pos, std::vector<std::uint32_t>& idx, std::size_t n, bool one_point) {
  pos = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0.5f}};
  if (one_point) pos = {{0.25f, 0.25f, 0.125f}, {0.25f, 0.25f, 0.125f}, {0.25f, 0.25f, 0.125f}};
  idx.resize(3 * n);
  for (std::size_t i = 0; i < idx.size(); ++i) idx[i] = static_cast<std::uint32_t>(i % 3);
  return {pos, idx};
}

/// A million triangles (a tenth of it under sanitizers: same paths, bounded time).
std::size_t million() { return sanitized_scale(1'000'000); }

class Pathological : public ::testing::TestWithParam<std::string> {};

TEST_P(Pathological, AMillionIdenticalTriangles) {
  std::vector<Vec3> pos;
  std::vector<std::uint32_t> idx;
  const std::size_t n = million();
  const SceneView view = stacked(pos, idx, n, false);
  auto accel = make_accel(GetParam());
  const Timer timer;
  accel->build(view, BuildConfig{});
  const double ms = timer.ms();
  std::printf("%s: %zu identical triangles built in %.0f ms, %.1f bytes/triangle\n", GetParam().c_str(), n, ms,
              static_cast<double>(accel->memory().total()) / static_cast<double>(n));
  // Bounded memory: no structure may blow up on identical boxes (the kd-tree
  // references a triangle from every leaf it overlaps; splitting identical
  // boxes cannot separate them, so it must stop).
  EXPECT_LT(accel->memory().total(), 400 * n) << GetParam();
  // Correct: a ray through the triangle hits it at t = 1 + z, one that
  // passes beside it misses.
  Ray r{{0.25f, 0.25f, -1.0f}, 0.0f, {0, 0, 1}, kInfinity};
  Hit h;
  ASSERT_TRUE(accel->intersect(r, h)) << GetParam();
  EXPECT_NEAR(h.t, 1.0f + 0.125f, 1e-5f);
  EXPECT_LT(h.prim, n);
  EXPECT_TRUE(accel->occluded({{0.25f, 0.25f, -1.0f}, 0.0f, {0, 0, 1}, kInfinity}));
  Ray miss{{0.9f, 0.9f, -1.0f}, 0.0f, {0, 0, 1}, kInfinity};
  EXPECT_FALSE(accel->intersect(miss, h)) << GetParam();
  if (accel->supports_refit()) {
    pos[2].z = 1.5f;  // Tilt the triangle: now hit at z = 0.375 at (0.25, 0.25).
    accel->refit(view);
    Ray again{{0.25f, 0.25f, -1.0f}, 0.0f, {0, 0, 1}, kInfinity};
    ASSERT_TRUE(accel->intersect(again, h)) << GetParam();
    EXPECT_NEAR(h.t, 1.375f, 1e-5f);
  }
}

TEST_P(Pathological, AMillionTrianglesOnOnePoint) {
  std::vector<Vec3> pos;
  std::vector<std::uint32_t> idx;
  const std::size_t n = million();
  const SceneView view = stacked(pos, idx, n, true);
  auto accel = make_accel(GetParam());
  accel->build(view, BuildConfig{});
  EXPECT_LT(accel->memory().total(), 400 * n) << GetParam();
  // Zero-area triangles are never hit, not even by a ray through the point.
  Ray r{{0.25f, 0.25f, -1.0f}, 0.0f, {0, 0, 1}, kInfinity};
  Hit h;
  EXPECT_FALSE(accel->intersect(r, h)) << GetParam();
  EXPECT_FALSE(accel->occluded({{0.25f, 0.25f, -1.0f}, 0.0f, {0, 0, 1}, kInfinity})) << GetParam();
}

std::vector<std::string> structures_without_brute() {
  std::vector<std::string> names;
  for (const auto& n : accel_names())
    if (n != "brute") names.push_back(n);  // Brute force holds no structure to blow up.
  return names;
}

INSTANTIATE_TEST_SUITE_P(Builders, Pathological, ::testing::ValuesIn(structures_without_brute()), structure_param_name);

/// Sets $ATRACER_MEMORY_LIMIT for one scope.
struct MemoryLimit {
  explicit MemoryLimit(const char* v) { setenv("ATRACER_MEMORY_LIMIT", v, 1); }
  ~MemoryLimit() { unsetenv("ATRACER_MEMORY_LIMIT"); }
  MemoryLimit(const MemoryLimit&) = delete;
  MemoryLimit& operator=(const MemoryLimit&) = delete;
};

TEST(Memory, ByteCounts) {
  EXPECT_EQ(parse_byte_count("123", "x"), 123u);
  EXPECT_EQ(parse_byte_count("64K", "x"), 64u << 10);
  EXPECT_EQ(parse_byte_count("3M", "x"), 3u << 20);
  EXPECT_EQ(parse_byte_count("2G", "x"), 2ull << 30);
  expect_error([] { parse_byte_count("12Q", "ATRACER_MEMORY_LIMIT"); }, {"ATRACER_MEMORY_LIMIT", "'12Q' is not a byte count"});
  expect_error([] { parse_byte_count("", "x"); }, {"not a byte count"});
  // Too many for 64 bits: said so (it used to be "not a byte count", and 17179869184G wrapped to 0).
  expect_error([] { parse_byte_count("99999999999999999999", "x"); }, {"more bytes than 64 bits can count"});
  expect_error([] { parse_byte_count("17179869184G", "x"); }, {"more bytes than 64 bits can count"});
  EXPECT_EQ(format_bytes(512), "512 B");
  EXPECT_EQ(format_bytes(3u << 20), "3.0 MiB");
  EXPECT_GT(available_memory(), 64u << 20);  // this machine has memory to spare
  {
    const MemoryLimit limit("1M");
    EXPECT_EQ(available_memory(), 1u << 20);
  }
}

TEST(Memory, ASceneLargerThanMemoryFailsBeforeAllocating) {
  // 1e11 triangles would need terabytes: refused on any machine, at once.
  expect_error([] { make_random_triangles(100'000'000'000ull, 1); },
               {"random triangles", "100000000000 random triangles needs about", "TiB of memory but only"});
}

TEST(Memory, RealScenesOverALimitFailWithTheirNameAndSize) {
  ATRACER_REQUIRE_SHARED_SCENES();
  const MemoryLimit limit("1M");
  const std::string ply = shared_scenes() + "/horse-cyberware/horse.ply";
  expect_error([&] { load_scene_path(ply); },
               {ply, "a scene of 48485 vertices and 96966 faces needs about", "only 1.0 MiB is available"});
  const std::string obj = shared_scenes() + "/wooddoll/wooddoll_%02d.obj";
  // 1 MiB holds three of the wooddoll's frames, not its 29: they stream (streamed_frames_test.cpp).
  EXPECT_NE(dynamic_cast<const StreamedFrames*>(load_scene_path(obj).frames.get()), nullptr);
  const MemoryLimit less("64K");
  expect_error([&] { load_scene_path(obj); }, {"wooddoll_00.obj", "29 frames of", "needs about", "only 64.0 KiB"});
}

TEST(Limits, AbsurdCommandLineValuesAreUsageErrorsNamingTheRange) {
  const std::pair<const char*, const char*> cases[] = {
      {"-res 100000 100000", "-res: 100000 is out of range [1, 16384]"},
      {"--spp 100000000", "--spp: 100000000 is out of range [1, 1048576]"},
      {"-th 100000", "-th: 100000 is out of range [1, 1024]"},
      {"--animate explode:100000000", "--animate: 100000000 is out of range [1, 100000]"},
      {"--ao-samples 0", "--ao-samples: 0 is out of range [1, 65536]"},
      {"--frames 0:99999999999999999999999", "frame 99999999999999999999999 is out of range"},
      {"-bn 99999999999", "-bn: 99999999999 is out of range"},
  };
  for (const auto& [args, message] : cases) {
    std::string out;
    EXPECT_EQ(run_command(std::string(ATRACER_BINARY) + " " + args + " -q", &out), 2) << args << ": " << out;
    EXPECT_NE(out.find(message), std::string::npos) << args << ": " << out;
  }
}

TEST(Memory, AnImageLargerThanMemoryIsAClearErrorFromTheCli) {
  std::string out;
  const int code = run_command("ATRACER_MEMORY_LIMIT=64M " + std::string(ATRACER_BINARY) +
                                   " -res 16384 16384 --frames 0:0 -q --out " + temp_dir("huge_image"),
                               &out);
  EXPECT_EQ(code, 1) << out;
  EXPECT_NE(out.find("-res: a 16384x16384 image needs about 4.8 GiB of memory but only 64.0 MiB"), std::string::npos)
      << out;
  // A bad limit is an error too, not ignored.
  EXPECT_EQ(run_command("ATRACER_MEMORY_LIMIT=lots " + std::string(ATRACER_BINARY) + " info", &out), 1) << out;
  EXPECT_NE(out.find("ATRACER_MEMORY_LIMIT: 'lots' is not a byte count"), std::string::npos) << out;
}

}  // namespace
}  // namespace atracer::test
