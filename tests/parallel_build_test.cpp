// Builds on several threads: the tree must not depend on the thread count
// (same nodes, same order, byte for byte), so images stay bit-identical. The
// scenes are big enough for every builder's wide splits and tasks (nodes of
// more than 4096 references: common/build_tasks.h).
// TSan runs these with real threads.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <mutex>
#include <numeric>
#include <optional>
#include <thread>

#include "atracer/accel/accel.h"
#include "atracer/accel/bvh/binned_sah.h"
#include "atracer/accel/common/build_tasks.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/accel/serialize.h"
#include "atracer/scene/procedural.h"
#include "atracer/util/parallel.h"
#include "atracer/util/rng.h"
#include "test_util.h"

namespace atracer::test {
namespace {

/// Random triangles, and a cluster of coincident ones (the object-median fallback in big nodes).
Scene big_scene(std::size_t n, std::uint64_t seed) {
  std::vector<Triangle> tris = scene_triangles(make_random_triangles(n, seed));
  for (std::size_t i = 0; i < n / 4; ++i) tris.push_back(Triangle{{0.5f, 0.5f, 0.5f}, {0.6f, 0.5f, 0.5f}, {0.5f, 0.6f, 0.5f}});
  return scene_from_triangles(tris, "big");
}

class EveryStructure : public ::testing::TestWithParam<std::string> {};

TEST_P(EveryStructure, BuildsTheSameTreeOnOneTwoAndThreeThreads) {
  const Scene scene = big_scene(sanitized_scale(40000, 4), 11);
  const FrameData f(scene, 0);
  std::string first;
  for (unsigned threads : {1u, 2u, 3u}) {
    BuildConfig c;
    c.threads = threads;
    auto a = make_accel(GetParam());
    if (!a->supports_save()) GTEST_SKIP() << GetParam() << " cannot be saved, so its tree cannot be compared";
    build_structure(*a, f.view(), c);
    const std::string bytes = save_structure(*a, f.view(), c);
    if (threads == 1) first = bytes;
    else EXPECT_TRUE(bytes == first) << threads << " build threads gave another " << GetParam();
  }
}

// Every loop of a build, and of a refit, runs on the executor's kept
// threads: the scheduler's workers never start a loop inside a loop (their
// splits get one thread), so no build starts threads of its own, which a
// loop inside a loop would (util/parallel.h).
TEST_P(EveryStructure, BuildsAndRefitsWithoutStartingThreadsOfTheirOwn) {
  const Scene scene = big_scene(sanitized_scale(40000, 4), 13);
  const FrameData f(scene, 0);
  BuildConfig c;
  c.threads = 3;
  auto a = make_accel(GetParam());
  if (GetParam().rfind("embree", 0) == 0) GTEST_SKIP() << "Embree keeps threads of its own";
  const std::size_t before = detail::loop_threads_started().load();
  build_structure(*a, f.view(), c);
  if (a->supports_refit()) a->refit(f.view());
  EXPECT_EQ(detail::loop_threads_started().load(), before) << GetParam() << " started threads beside the executor's";
}

// Refit too: on any thread count it gives the same bytes, and a refit to the
// positions the tree was built for gives back the built tree and its SAH cost
// exactly (the leaf boxes a refit computes are the boxes the build found).
TEST_P(EveryStructure, RefitsTheSameOnOneTwoAndThreeThreadsAndToTheBuildFrameExactly) {
  const Scene scene = big_scene(sanitized_scale(40000, 4), 12);
  const FrameData f(scene, 0);
  std::vector<Vec3> moved(f.view().positions.begin(), f.view().positions.end());
  Rng rng(5);
  for (Vec3& p : moved) p = p * 1.5f + Vec3{rng.uniform(), rng.uniform(), rng.uniform()} * 0.05f;
  SceneView moved_view = f.view();
  moved_view.positions = moved;
  std::string first;
  for (unsigned threads : {1u, 2u, 3u}) {
    BuildConfig c;
    c.threads = threads;
    auto a = make_accel(GetParam());
    if (!a->supports_save() || !a->supports_refit()) GTEST_SKIP() << GetParam() << " is not saved or refitted";
    build_structure(*a, f.view(), c);
    const std::string built = save_structure(*a, f.view(), c);
    const double built_cost = a->sah_cost();
    a->refit(f.view());
    EXPECT_TRUE(save_structure(*a, f.view(), c) == built) << GetParam() << ": refit to the build's positions changed the tree";
    // The build sums its cost without a sweep (sbvh, bvh8: sum_slot_sah):
    // the same boxes in the same order give the same sum, bit for bit.
    EXPECT_EQ(a->sah_cost(), built_cost) << GetParam() << ": the refit's SAH cost is not the build's";
    a->refit(moved_view);
    const std::string bytes = save_structure(*a, moved_view, c);
    if (a->node_count() > 0) {
      EXPECT_FALSE(bytes == built) << GetParam() << ": a refit to moved positions changed nothing";
    }
    if (threads == 1) first = bytes;
    else EXPECT_TRUE(bytes == first) << threads << " threads refitted " << GetParam() << " otherwise";
  }
}

INSTANTIATE_TEST_SUITE_P(All, EveryStructure, ::testing::ValuesIn(accel_names()), structure_param_name);

TEST(BinnedSah, ParallelTreeHoldsEveryReferenceOnceInNestedBoxes) {
  // The builder sees only PrimRefs: random boxes, some of them coincident.
  const std::size_t n = sanitized_scale(50000, 5);
  Rng rng(3, 0);
  std::vector<PrimRef> refs(n);
  for (std::size_t i = 0; i < n; ++i) {
    const Vec3 c = i % 5 == 0 ? Vec3{0.25f, 0.25f, 0.25f} : Vec3{rng.uniform(), rng.uniform(), rng.uniform()};
    const Vec3 h{0.01f * rng.uniform(), 0.01f * rng.uniform(), 0.01f * rng.uniform()};
    refs[i] = {BBox{c - h, c + h}, c};
  }
  for (unsigned threads : {1u, 3u}) {
    BuildConfig c;
    c.threads = threads;
    c.max_leaf = 4;
    BinaryTree t;
    build_binned_sah(refs, c, t);
    std::vector<std::uint32_t> sorted(t.prim_ids.begin(), t.prim_ids.end());
    std::sort(sorted.begin(), sorted.end());
    std::vector<std::uint32_t> all(n);
    std::iota(all.begin(), all.end(), 0u);
    ASSERT_EQ(sorted, all) << "prim_ids is a permutation";
    std::vector<int> parents(t.nodes.size(), 0);
    std::size_t leaves = 0, covered = 0;
    for (std::size_t k = 0; k < t.nodes.size(); ++k) {
      const BvhNode& node = t.nodes[k];
      if (node.is_leaf()) {
        ++leaves;
        covered += node.count;
        EXPECT_LE(node.count, c.max_leaf);
        for (std::uint32_t i = node.first; i < node.first + node.count; ++i) {
          const BBox& b = refs[t.prim_ids[i]].bounds;
          EXPECT_TRUE(node.bounds.lo.x <= b.lo.x && node.bounds.hi.x >= b.hi.x && node.bounds.lo.y <= b.lo.y &&
                      node.bounds.hi.z >= b.hi.z);
        }
        continue;
      }
      ASSERT_GT(node.first, k) << "children follow their parent (refit's reverse sweep)";
      ASSERT_LT(node.first + 1, t.nodes.size());
      for (std::uint32_t ch : {node.first, node.first + 1}) {
        ++parents[ch];
        const BBox& b = t.nodes[ch].bounds;
        EXPECT_TRUE(node.bounds.lo.x <= b.lo.x && node.bounds.hi.x >= b.hi.x && node.bounds.lo.z <= b.lo.z &&
                    node.bounds.hi.y >= b.hi.y)
            << "node " << k << " holds child " << ch;
      }
    }
    EXPECT_EQ(parents[0], 0);
    for (std::size_t k = 1; k < parents.size(); ++k) ASSERT_EQ(parents[k], 1) << "node " << k << " has one parent";
    EXPECT_EQ(leaves, t.leaves);
    EXPECT_EQ(covered, n) << "the leaves hold every reference once";
    EXPECT_EQ(t.nodes.size(), 2 * leaves - 1);
  }
}

// The scheduler on its own: a range split unevenly (a third, two thirds)
// until 500 or fewer are left. The layout (every split's node, its first
// child, its range; then every subtree's node and range, in order) is the
// same on 1 to 4 threads and is the breadth-first numbering written out
// here; with several threads the top splits get all of them (the wide
// phase) and the smaller ones one; an error thrown deep in the tree reaches
// the caller from any thread count.
struct RangeTask { std::uint32_t begin, end; };
using RangeTasks = BuildTasks<RangeTask, std::uint32_t, std::vector<std::uint32_t>>;

std::vector<std::uint32_t> scheduled_layout(unsigned threads, std::vector<unsigned>* split_threads,
                                            std::optional<std::uint32_t> fail_at = std::nullopt) {
  RangeTasks tasks(RangeTask{0, 100000});
  std::mutex m;
  auto size = [](const RangeTask& t) { return std::size_t{t.end - t.begin}; };
  tasks.run(
      threads, size, [](const RangeTask& t) { return t.end - t.begin > 500; }, size,
      [&](const RangeTask& t, unsigned th, std::vector<RangeTask>& kids) {
        if (fail_at && t.begin <= *fail_at && *fail_at < t.end && t.end - t.begin < 2000) throw Error("deep split failed");
        if (split_threads) {
          const std::lock_guard<std::mutex> lock(m);
          split_threads->push_back(th);
        }
        const std::uint32_t mid = t.begin + (t.end - t.begin) / 3;
        kids.push_back({t.begin, mid});
        kids.push_back({mid, t.end});
        return mid;
      },
      [](const RangeTask& t, std::vector<std::uint32_t>& sub) { sub = {t.begin, t.end}; });
  std::vector<std::uint32_t> out;
  tasks.lay_out([&](const RangeTasks::Record& rec, std::uint32_t first) { out.insert(out.end(), {rec.node, first, rec.task.begin, *rec.split}); },
                [&](const RangeTasks::Record& rec) { out.insert(out.end(), {rec.node, rec.built[0], rec.built[1]}); });
  return out;
}

TEST(BuildTasks, LaysOutBreadthFirstOnAnyThreadCountAndGivesTheTopSplitsEveryThread) {
  // The reference: the breadth-first walk, split nodes first, subtrees after.
  std::vector<std::uint32_t> expect, subtrees;
  std::vector<std::pair<RangeTask, std::uint32_t>> level{{{0, 100000}, 0}}, next;
  std::uint32_t count = 1;
  while (!level.empty()) {
    next.clear();
    for (const auto& [t, node] : level) {
      if (t.end - t.begin <= 500) {
        subtrees.insert(subtrees.end(), {node, t.begin, t.end});
        continue;
      }
      const std::uint32_t mid = t.begin + (t.end - t.begin) / 3;
      expect.insert(expect.end(), {node, count, t.begin, mid});
      next.push_back({{t.begin, mid}, count++});
      next.push_back({{mid, t.end}, count++});
    }
    std::swap(level, next);
  }
  expect.insert(expect.end(), subtrees.begin(), subtrees.end());
  for (unsigned threads : {1u, 2u, 3u, 4u}) {
    std::vector<unsigned> split_threads;
    EXPECT_EQ(scheduled_layout(threads, &split_threads), expect) << threads << " threads";
    const auto wide = static_cast<std::size_t>(std::count(split_threads.begin(), split_threads.end(), threads));
    if (threads == 1) continue;
    EXPECT_GE(wide, 1u) << "the root is split with every thread";
    EXPECT_LT(wide, split_threads.size()) << "the smaller splits run one per thread";
  }
  for (unsigned threads : {1u, 2u, 3u}) {
    EXPECT_THROW(scheduled_layout(threads, nullptr, 77777u), Error) << threads << " threads";
  }
}

TEST(BinnedSah, SmallScenesKeepTheSequentialLayout) {
  // Up to 4096 references the whole tree is one subtree: the layout of the one-thread builder.
  const Scene s = make_random_triangles(3000, 5);
  const FrameData f(s, 0);
  const std::vector<PrimRef> refs = make_prim_refs(f.view());
  BinaryTree one, three;
  BuildConfig c;
  build_binned_sah(refs, c, one);
  c.threads = 3;
  build_binned_sah(refs, c, three);
  ASSERT_EQ(one.nodes.size(), three.nodes.size());
  EXPECT_EQ(one.prim_ids, three.prim_ids);
  EXPECT_EQ(0, std::memcmp(one.nodes.data(), three.nodes.data(), one.nodes.size() * sizeof(BvhNode)));
}

}  // namespace
}  // namespace atracer::test

namespace atracer::test {
namespace {

// A thread whose loops run beside the process's (the async rebuild's worker)
// gives itself an Executor: while the shared one is busy with another
// thread's loop, its loops run on kept threads of their own instead of
// starting threads for each loop; without the scope every one of them starts
// threads (the count the test also checks, so that it can fail).
TEST(Executor, AScopedExecutorKeepsItsOwnThreadsBesideABusySharedOne) {
  Executor own;
  auto loops_beside = [&](bool scoped) {
    std::atomic<bool> done{false};
    std::size_t started = 0;
    std::thread beside;
    // The shared executor's loop holds it until the other thread is done.
    parallel_for(2, 2, [&](std::size_t task, unsigned) {
      if (task == 1) {
        beside = std::thread([&] {
          std::optional<ExecutorScope> scope;
          if (scoped) scope.emplace(own);
          const std::size_t before = detail::loop_threads_started().load();
          for (int loop = 0; loop < 5; ++loop) {
            std::atomic<std::size_t> sum{0};
            parallel_for(64, 3, [&](std::size_t i, unsigned) { sum += i; });
            EXPECT_EQ(sum.load(), 64u * 63u / 2u);
          }
          started = detail::loop_threads_started().load() - before;
          done = true;
        });
        return;
      }
      while (!done) std::this_thread::yield();
    });
    beside.join();
    return started;
  };
  EXPECT_EQ(loops_beside(true), 0u) << "the scoped executor's kept threads ran every loop";
  EXPECT_EQ(loops_beside(false), 10u) << "without it, each of the 5 loops started 2 threads";
  EXPECT_EQ(&Executor::current(), &Executor::shared()) << "the scope ended with the thread";
}

}  // namespace
}  // namespace atracer::test
