// Core types: boxes, the triangle test, the slab test, RNG and parallel loop.
#include <gtest/gtest.h>
#include <sys/mman.h>
#include <unistd.h>

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>
#include <thread>
#include <set>

#include "atracer/core/box_test.h"
#include "atracer/core/triangle.h"
#include "atracer/util/aligned.h"
#include "atracer/util/error.h"
#include "atracer/util/parallel.h"
#include "atracer/util/rng.h"

namespace atracer {
namespace {

TEST(BBox, EmptyExtendAndArea) {
  BBox b;
  EXPECT_TRUE(b.empty());
  EXPECT_EQ(b.half_area(), 0.0f);
  b.extend(Vec3{0, 0, 0});
  b.extend(Vec3{1, 2, 3});
  EXPECT_FALSE(b.empty());
  EXPECT_FLOAT_EQ(b.half_area(), 1 * 2 + 2 * 3 + 3 * 1);
  EXPECT_TRUE(b.contains(Vec3{0.5f, 1, 1}));
  EXPECT_FALSE(b.contains(Vec3{1.5f, 1, 1}));
  EXPECT_EQ(b.center(), (Vec3{0.5f, 1, 1.5f}));
}

TEST(Triangle, MollerTrumboreHitGivesTAndBarycentrics) {
  const Vec3 p0{0, 0, 0}, p1{1, 0, 0}, p2{0, 1, 0};
  float t, u, v;
  ASSERT_TRUE(intersect_triangle({0.25f, 0.5f, 2}, {0, 0, -1}, 0, kInfinity, p0, p1, p2, t, u, v));
  EXPECT_FLOAT_EQ(t, 2.0f);
  EXPECT_FLOAT_EQ(u, 0.25f);
  EXPECT_FLOAT_EQ(v, 0.5f);
  // Two-sided: from below too.
  ASSERT_TRUE(intersect_triangle({0.25f, 0.5f, -3}, {0, 0, 2}, 0, kInfinity, p0, p1, p2, t, u, v));
  EXPECT_FLOAT_EQ(t, 1.5f);
}

TEST(Triangle, MissesOutsideAndBeyondTheInterval) {
  const Vec3 p0{0, 0, 0}, p1{1, 0, 0}, p2{0, 1, 0};
  float t, u, v;
  EXPECT_FALSE(intersect_triangle({0.8f, 0.8f, 1}, {0, 0, -1}, 0, kInfinity, p0, p1, p2, t, u, v));
  EXPECT_FALSE(intersect_triangle({0.2f, 0.2f, 1}, {0, 0, -1}, 0, 0.5f, p0, p1, p2, t, u, v));
  EXPECT_FALSE(intersect_triangle({0.2f, 0.2f, 1}, {0, 0, -1}, 1.5f, kInfinity, p0, p1, p2, t, u, v));
  EXPECT_FALSE(intersect_triangle({0.2f, 0.2f, 1}, {0, 0, 1}, 0, kInfinity, p0, p1, p2, t, u, v));
}

TEST(Triangle, EdgeOnRaysAndZeroAreaTrianglesAreMisses) {
  float t, u, v;
  // A ray in the triangle's own plane, through a vertex.
  EXPECT_FALSE(intersect_triangle({-1, 0, 0}, {1, 0, 0}, 0, kInfinity, {0, 0, 0}, {1, 0, 0}, {0, 1, 0}, t, u, v));
  // A triangle whose corners lie on one line.
  EXPECT_FALSE(intersect_triangle({0.5f, 0, 1}, {0, 0, -1}, 0, kInfinity, {0, 0, 0}, {1, 0, 0}, {0.5f, 0, 0}, t, u, v));
}

TEST(BoxTest, HitsMissesAndRaysLyingInAFacePlane) {
  const BBox b({0, 0, 0}, {1, 1, 1});
  float tn;
  EXPECT_TRUE(intersect_box(b, RayPrecomp({{-1, 0.5f, 0.5f}, 0, {1, 0, 0}, kInfinity}), 0, kInfinity, tn));
  EXPECT_FLOAT_EQ(tn, 1.0f);
  EXPECT_FALSE(intersect_box(b, RayPrecomp({{-1, 1.5f, 0.5f}, 0, {1, 0, 0}, kInfinity}), 0, kInfinity, tn));
  // Parallel to x, lying exactly in the faces y = 1 and z = 0: boxes are closed.
  EXPECT_TRUE(intersect_box(b, RayPrecomp({{-1, 1, 0}, 0, {1, 0, 0}, kInfinity}), 0, kInfinity, tn));
  // Negative zero components behave like positive ones.
  EXPECT_TRUE(intersect_box(b, RayPrecomp({{2, 1, 0}, 0, {-1, -0.0f, -0.0f}, kInfinity}), 0, kInfinity, tn));
  // Interval ends before the box.
  EXPECT_FALSE(intersect_box(b, RayPrecomp({{-1, 0.5f, 0.5f}, 0, {1, 0, 0}, kInfinity}), 0, 0.9f, tn));
  // Origin inside: entry is tmin.
  EXPECT_TRUE(intersect_box(b, RayPrecomp({{0.5f, 0.5f, 0.5f}, 0, {0.3f, -1, 0.2f}, kInfinity}), 0, kInfinity, tn));
  EXPECT_EQ(tn, 0.0f);
}

TEST(ConservativeBounds, ContainsTheTriangleAndGrowsByUlpsOnly) {
  const Triangle t{{1, 2, 3}, {-4, 5, 6}, {7, -8, 1000}};
  const BBox b = conservative_bounds(t);
  EXPECT_TRUE(b.contains(t.bounds()));
  EXPECT_LT(b.hi.z - 1000.0f, 1e-3f);
}

TEST(Rng, DeterministicAndInRange) {
  Rng a(7), b(7), c(8);
  bool differs = false;
  for (int i = 0; i < 1000; ++i) {
    const float x = a.uniform();
    EXPECT_EQ(x, b.uniform());
    differs = differs || x != c.uniform();
    EXPECT_GE(x, 0.0f);
    EXPECT_LT(x, 1.0f);
    EXPECT_LT(a.below(10), 10u);
    b.below(10);
    c.below(10);
  }
  EXPECT_TRUE(differs);
}

TEST(ParallelFor, RunsEveryTaskOnceAndRethrows) {
  std::vector<std::atomic<int>> seen(1000);
  parallel_for(seen.size(), 3, [&](std::size_t i, unsigned worker) {
    EXPECT_LT(worker, 3u);
    seen[i]++;
  });
  for (auto& s : seen) EXPECT_EQ(s.load(), 1);
  EXPECT_THROW(parallel_for(100, 2, [](std::size_t i, unsigned) { if (i == 37) throw Error("boom"); }), Error);
}

// The kept pool serves one loop at a time: a loop inside a task (on the
// caller's thread, worker 0, or on a pool thread) and loops from two threads
// at once start threads of their own, and every task still runs once.
TEST(ParallelFor, NestedAndConcurrentLoopsRunEveryTaskOnce) {
  std::vector<std::atomic<int>> seen(64 * 64);
  parallel_for(64, 2, [&](std::size_t i, unsigned) {
    parallel_for(64, 2, [&](std::size_t j, unsigned worker) {
      EXPECT_LT(worker, 2u);
      seen[i * 64 + j]++;
    });
  });
  for (auto& s : seen) EXPECT_EQ(s.load(), 1);
  std::vector<std::atomic<int>> a(5000), b(5000);
  std::thread other([&] { parallel_for(b.size(), 3, [&](std::size_t i, unsigned) { b[i]++; }); });
  parallel_for(a.size(), 3, [&](std::size_t i, unsigned) { a[i]++; });
  other.join();
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].load(), 1);
    EXPECT_EQ(b[i].load(), 1);
  }
  // The pool is reused: many small loops in a row.
  std::atomic<int> total{0};
  for (int k = 0; k < 200; ++k) parallel_for(3, 3, [&](std::size_t, unsigned) { total++; });
  EXPECT_EQ(total.load(), 600);
}

TEST(ErrorMessage, NamesFileAndLine) {
  const Error e("scene.obj", 12, "bad face");
  EXPECT_STREQ(e.what(), "scene.obj:12: bad face");
  EXPECT_EQ(e.line(), 12u);
  EXPECT_STREQ(Error("scene.obj", 0, "empty").what(), "scene.obj: empty");
}

}  // namespace

namespace {

/// The VmFlags of the mapping holding `addr` (/proc/self/smaps), "" if none.
std::string vm_flags_at(std::uintptr_t addr) {
  std::ifstream smaps("/proc/self/smaps");
  std::string line;
  bool inside = false;
  while (std::getline(smaps, line)) {
    std::uintptr_t lo = 0, hi = 0;
    char dash = 0;
    std::istringstream range(line);
    if (range >> std::hex >> lo >> dash >> hi && dash == '-' && line.find(':') > line.find(' ')) {
      inside = lo <= addr && addr < hi;
      continue;
    }
    if (inside && line.rfind("VmFlags:", 0) == 0) return line;
  }
  return "";
}

}  // namespace

TEST(HugePages, ReserveHugeKeepsTheContentsAndAdvisesTheBlock) {
  std::vector<std::uint32_t> v{1, 2, 3};
  reserve_huge(v, 4u << 20);  // 16 MiB
  ASSERT_GE(v.capacity(), 4u << 20);
  EXPECT_EQ(v, (std::vector<std::uint32_t>{1, 2, 3}));
  const auto block = reinterpret_cast<std::uintptr_t>(v.data());
  v.resize(4u << 20, 7u);
  EXPECT_EQ(reinterpret_cast<std::uintptr_t>(v.data()), block);  // no second allocation
  EXPECT_EQ(v[2], 3u);
  EXPECT_EQ(v.back(), 7u);
  std::vector<std::uint32_t> small;
  reserve_huge(small, 100);  // under 2 MiB: a plain reserve
  EXPECT_GE(small.capacity(), 100u);
  if (!std::filesystem::exists("/sys/kernel/mm/transparent_hugepage")) {
    GTEST_SKIP() << "this kernel has no transparent huge pages, so nothing can be advised";
  }
  // The first 2 MiB boundary past the block's start lies in a mapping advised MADV_HUGEPAGE ("hg").
  constexpr std::uintptr_t kHuge = std::uintptr_t{2} << 20;
  const std::uintptr_t inner = (block + kHuge - 1) & ~(kHuge - 1);
  EXPECT_NE(vm_flags_at(inner).find(" hg"), std::string::npos) << vm_flags_at(inner);
}

TEST(HugePages, ReserveFilledFaultsInTheRoomItsResizeWrites) {
  // A fresh block (48 MiB, mapped of its own): reserve_filled faults its
  // room in before anything writes to it (mincore: every page resident).
  std::vector<std::uint32_t> v{1, 2, 3};
  reserve_filled(v, 12u << 20);
  ASSERT_GE(v.capacity(), 12u << 20);
  EXPECT_EQ(v, (std::vector<std::uint32_t>{1, 2, 3}));
  const std::size_t page = static_cast<std::size_t>(::sysconf(_SC_PAGESIZE));
  // The whole pages from past the three elements kept to the room's end.
  auto* const first = reinterpret_cast<std::byte*>(v.data() + 3);
  auto* const end = reinterpret_cast<std::byte*>(v.data() + (12u << 20));
  std::byte* const lo = first + (page - reinterpret_cast<std::uintptr_t>(first) % page) % page;
  const std::size_t bytes = static_cast<std::size_t>(end - lo) / page * page;
  std::vector<unsigned char> resident(bytes / page);
  ASSERT_EQ(::mincore(lo, bytes, resident.data()), 0);
  std::size_t in = 0;
  for (const unsigned char r : resident) in += r & 1u;
  if (in == 0 && ::madvise(lo, page, MADV_POPULATE_WRITE) != 0) {
    GTEST_SKIP() << "this kernel cannot prefault (MADV_POPULATE_WRITE, Linux 5.14)";
  }
  EXPECT_EQ(in, resident.size()) << "pages resident before the resize";
  v.resize(12u << 20, 5u);
  EXPECT_EQ(v[2], 3u);
  EXPECT_EQ(v.back(), 5u);
}

TEST(HugePages, AGrowingVectorsLargeBlocksAreAdvisedBeforeItMovesIntoThem) {
  AlignedVector<std::uint32_t> v;
  for (std::uint32_t i = 0; i < (3u << 20); ++i) v.push_back(i);  // 12 MiB, grown by doubling
  for (std::uint32_t i = 0; i < (3u << 20); i += 4099) ASSERT_EQ(v[i], i);
  const auto block = reinterpret_cast<std::uintptr_t>(v.data());
  constexpr std::uintptr_t kHuge = std::uintptr_t{2} << 20;
  EXPECT_EQ(block % kHuge, 0u) << "a block of 2 MiB or more starts on a huge page";
  AlignedVector<std::uint8_t> small(1000, 7);
  EXPECT_EQ(reinterpret_cast<std::uintptr_t>(small.data()) % 64, 0u);
  EXPECT_EQ(small[999], 7);
  if (!std::filesystem::exists("/sys/kernel/mm/transparent_hugepage")) {
    GTEST_SKIP() << "this kernel has no transparent huge pages, so nothing can be advised";
  }
  EXPECT_NE(vm_flags_at(block).find(" hg"), std::string::npos) << vm_flags_at(block);
}

TEST(HugePages, ALargeBlockTakesWholeHugePagesToItsLastByte) {
  // 2.5 MiB: its second huge page holds its last half MiB. A block that
  // ended inside a huge page left that part to 4 KiB faults (not advised,
  // and not a whole huge page of the mapping); under 4 MiB none was advised.
  AlignedVector<std::uint8_t> v(std::size_t{5} << 19, 3);
  constexpr std::uintptr_t kHuge = std::uintptr_t{2} << 20;
  const auto block = reinterpret_cast<std::uintptr_t>(v.data());
  EXPECT_EQ(block % kHuge, 0u) << "a block of 2 MiB or more starts on a huge page";
  EXPECT_EQ(huge_block_bytes(std::size_t{5} << 19), std::size_t{4} << 20);
  EXPECT_EQ(huge_block_bytes(std::size_t{1} << 20), std::size_t{1} << 20) << "a small block keeps its size";
  EXPECT_EQ(v.back(), 3);
  if (!std::filesystem::exists("/sys/kernel/mm/transparent_hugepage")) {
    GTEST_SKIP() << "this kernel has no transparent huge pages, so nothing can be advised";
  }
  const auto last = reinterpret_cast<std::uintptr_t>(&v.back());
  EXPECT_NE(vm_flags_at(last).find(" hg"), std::string::npos) << vm_flags_at(last);
  EXPECT_NE(vm_flags_at(block).find(" hg"), std::string::npos) << vm_flags_at(block);
}

}  // namespace atracer
