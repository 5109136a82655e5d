// Invariants of each structure: node sizes, every triangle referenced exactly
// once (the kd-tree: at least once), planes and boxes that bound what lies
// below them (so the clipped intervals of the traversal nest), leaf sizes
// within mlt, and memory as documented; before and after refit.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <functional>
#include <cmath>
#include <limits>
#include <map>
#include <set>

#include "atracer/accel/bih/bih.h"
#include "atracer/accel/bvh8/bvh8.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/accel/common/slot_nodes.h"
#include "atracer/accel/common/wide_collapse.h"
#include "atracer/util/blob.h"
#include "atracer/util/error.h"
#include "atracer/accel/kdtree/kdtree.h"
#include "atracer/accel/sbih/sbih.h"
#include "atracer/accel/sbih2/sbih2.h"
#include "atracer/accel/sbvh/sbvh.h"
#include "atracer/render/renderer.h"
#include "atracer/scene/procedural.h"
#include "test_util.h"

namespace atracer::test {
namespace {

/// A leaf: its packs and the region the hierarchy implies for it.
struct LeafVisit {
  std::uint32_t first, packs;
  BBox region;
};

/// The leaves of a slot-node BVH (sbvh, bvh8), checking that each child box
/// lies in its parent's; `per_node(k, used)` gets each node and its slots in use.
template <class Node, class PerNode>
std::vector<LeafVisit> slot_leaves(const AlignedVector<Node>& nodes, PerNode&& per_node) {
  std::vector<LeafVisit> out;
  std::vector<std::pair<std::uint32_t, BBox>> stack = {{0, BBox(Vec3{-kInfinity, -kInfinity, -kInfinity}, Vec3{kInfinity, kInfinity, kInfinity})}};
  while (!stack.empty()) {
    const auto [k, region] = stack.back();
    stack.pop_back();
    const Node& q = nodes[k];
    int used = 0;
    for (int c = 0; c < kSlots<Node>; ++c) {
      if (q.child[c] == Node::kEmptySlot) continue;
      ++used;
      const BBox box({q.bounds[0][c], q.bounds[2][c], q.bounds[4][c]}, {q.bounds[1][c], q.bounds[3][c], q.bounds[5][c]});
      EXPECT_TRUE(region.contains(box)) << "child box inside its parent's";
      if (q.child[c] & Node::kLeafBit) out.push_back({q.child[c] & ~Node::kLeafBit, q.packs[c], box});
      else stack.push_back({q.child[c], box});
    }
    per_node(k, used);
  }
  return out;
}

std::vector<LeafVisit> leaves_of(const Sbvh& s) {
  return slot_leaves(s.nodes(), [](std::uint32_t, int) {});
}

std::vector<LeafVisit> leaves_of(const Bvh8& s) {
  return slot_leaves(s.nodes(), [&](std::uint32_t k, int used) {
    const Bvh8Node& q = s.nodes()[k];
    for (int c = 0; c < Bvh8Node::kWidth; ++c) {
      EXPECT_EQ(q.child[c] == Bvh8Node::kEmptySlot, c >= used) << "slots in use come first";
    }
    // Every node but a lone root leaf's has at least two children, and the
    // collapse stops short of eight only when no inner child is left to adopt.
    if (s.node_count() > 1 || !(q.child[0] & Bvh8Node::kLeafBit)) {
      EXPECT_GE(used, 2) << "node " << k;
    }
    if (used < Bvh8Node::kWidth) {
      for (int c = 0; c < used; ++c) {
        EXPECT_TRUE(q.child[c] & Bvh8Node::kLeafBit) << "node " << k << " stopped early";
      }
    }
  });
}

std::vector<LeafVisit> leaves_of(const Bih& b) {
  std::vector<LeafVisit> out;
  std::vector<std::pair<std::uint32_t, BBox>> stack = {{0, b.bounds()}};
  while (!stack.empty()) {
    const auto [k, region] = stack.back();
    stack.pop_back();
    const BihNode& n = b.nodes()[k];
    if (n.is_leaf()) { out.push_back({n.index(), n.packs(), region}); continue; }
    const int a = static_cast<int>(n.axis());
    BBox l = region, r = region;
    l.hi[a] = std::min(l.hi[a], n.clip[0]);
    r.lo[a] = std::max(r.lo[a], n.clip[1]);
    stack.push_back({n.index(), l});
    stack.push_back({n.index() + 1, r});
  }
  return out;
}

std::vector<LeafVisit> leaves_of(const Sbih& s) {
  std::vector<LeafVisit> out;
  std::vector<std::pair<std::uint32_t, BBox>> stack = {{0, s.bounds()}};
  while (!stack.empty()) {
    const auto [k, region] = stack.back();
    stack.pop_back();
    const SbihNode& n = s.nodes()[k];
    if (n.is_leaf()) { out.push_back({n.ref, n.packs(), region}); continue; }
    const int a = static_cast<int>(n.axis());
    for (int c = 0; c < 4; ++c) {
      BBox child = region;
      if (c >= 1) child.lo[a] = std::max(child.lo[a], n.min[c - 1]);
      if (c <= 2) child.hi[a] = std::min(child.hi[a], n.max[c]);
      stack.push_back({n.ref + static_cast<std::uint32_t>(c), child});
    }
  }
  return out;
}

template <int K>
std::vector<LeafVisit> leaves_of(const Sbih2T<K>& s) {
  std::vector<LeafVisit> out;
  std::vector<std::pair<std::uint32_t, BBox>> stack = {{0, s.bounds()}};
  while (!stack.empty()) {
    const auto [k, region] = stack.back();
    stack.pop_back();
    const Sbih2NodeW<K>& n = s.nodes()[k];
    const int a = static_cast<int>(n.axis());
    for (int c = 0; c < K; ++c) {
      BBox child = region;
      child.lo[a] = std::max(child.lo[a], n.min[c]);
      child.hi[a] = std::min(child.hi[a], n.max[c]);
      if (n.is_leaf(c)) out.push_back({n.ref[c], n.packs(c), child});
      else stack.push_back({n.ref[c], child});
    }
  }
  return out;
}

std::vector<LeafVisit> leaves_of(const KdTree& t) {
  std::vector<LeafVisit> out;
  std::vector<std::pair<std::uint32_t, BBox>> stack = {{0, t.bounds()}};
  while (!stack.empty()) {
    const auto [k, region] = stack.back();
    stack.pop_back();
    const KdNode& n = t.nodes()[k];
    if (n.is_leaf()) { out.push_back({n.index(), n.packs(), region}); continue; }
    const int a = static_cast<int>(n.axis());
    BBox below = region, above = region;
    below.hi[a] = n.value;
    above.lo[a] = n.value;
    stack.push_back({k + 1, below});
    stack.push_back({n.index(), above});
  }
  return out;
}

bool overlaps(const BBox& a, const BBox& b) {
  return a.lo.x <= b.hi.x && b.lo.x <= a.hi.x && a.lo.y <= b.hi.y && b.lo.y <= a.hi.y && a.lo.z <= b.hi.z && b.lo.z <= a.hi.z;
}

/// Checks references, containment and leaf sizes for one built structure.
template <class S>
void check(const S& s, const SceneView& view, const BuildConfig& config, bool exactly_once, std::size_t node_size) {
  constexpr int W = S::kPackWidth;
  const std::vector<LeafVisit> leaves = leaves_of(s);
  std::vector<int> refs(view.triangle_count(), 0);
  std::size_t packs = 0;
  for (const LeafVisit& leaf : leaves) {
    packs += leaf.packs;
    // Hierarchies split every node above mlt; the kd-tree may keep a larger
    // leaf where SAH termination or its depth bound says splitting does not pay.
    if (exactly_once) {
      EXPECT_LE(leaf.packs, (config.max_leaf + W - 1) / W) << "leaf larger than mlt";
    }
    for (std::uint32_t p = leaf.first; p < leaf.first + leaf.packs; ++p)
      for (int l = 0; l < W; ++l) {
        const std::uint32_t id = s.triangles().id(p, l);
        if (id == kInvalidId) continue;
        ASSERT_LT(id, view.triangle_count());
        ++refs[id];
        const BBox tb = view.triangle(id).bounds();
        if (exactly_once) {
          EXPECT_TRUE(leaf.region.contains(tb)) << "triangle " << id << " outside the region its ancestors imply";
        } else {
          // The kd-tree places triangles by their conservative (ulp-padded) boxes.
          EXPECT_TRUE(overlaps(leaf.region, conservative_bounds(view.triangle(id))))
              << "triangle " << id << " does not touch its kd cell";
        }
      }
  }
  for (std::size_t i = 0; i < refs.size(); ++i) {
    if (exactly_once) {
      EXPECT_EQ(refs[i], 1) << "triangle " << i;
    } else {
      EXPECT_GE(refs[i], 1) << "triangle " << i;
    }
  }
  EXPECT_EQ(packs, s.triangles().pack_count()) << "every pack belongs to exactly one leaf";
  const MemoryStats m = s.memory();
  EXPECT_EQ(m.node_bytes, s.node_count() * node_size);
  EXPECT_EQ(m.ref_bytes, s.triangles().pack_count() * W * 4);
  EXPECT_EQ(m.triangle_bytes, config.leaf_layout == LeafLayout::index ? 0 : s.triangles().pack_count() * W * 36);
  EXPECT_EQ(s.triangles().indexed(), config.leaf_layout == LeafLayout::index);
}

template <class S>
void check_structure(std::size_t node_size, bool exactly_once, bool refit, FourWaySplit split = FourWaySplit::thesis,
                     bool sah_leaves = false, LeafLayout layout = LeafLayout::copy) {
  MarblesParams p;
  p.marbles = 12;
  p.frames = 12;
  const Scene scenes[] = {make_random_triangles(4000, 2), make_marbles(p)};
  for (const Scene& scene : scenes)
    for (unsigned mlt : {1u, 4u, 16u})
      for (unsigned bins : {2u, 8u, 32u}) {
        if (kSanitized && mlt == 4u && bins != 8u) continue;  // 7 of the 9 settings under the sanitizers
        SCOPED_TRACE(scene.name + " mlt " + std::to_string(mlt) + " bins " + std::to_string(bins));
        BuildConfig c;
        c.max_leaf = mlt;
        c.bins = bins;
        c.split = split;
        c.sah_leaves = sah_leaves;
        c.leaf_layout = layout;
        FrameData f(scene, 0);
        S s;
        s.build(f.view(), c);
        check(s, f.view(), c, exactly_once, node_size);
        if (refit && scene.frame_count() > 1) {
          const std::size_t nodes = s.node_count();
          for (std::size_t k = 1; k < scene.frame_count(); ++k) {
            f.load(scene, k);
            s.refit(f.view());
          }
          EXPECT_EQ(s.node_count(), nodes);
          check(s, f.view(), c, exactly_once, node_size);
        }
      }
}

TEST(NodeSizes, AsTheThesisSpecifies) {
  EXPECT_EQ(sizeof(QbvhNode), 128u);
  EXPECT_EQ(sizeof(Bvh8Node), 256u);
  EXPECT_EQ(sizeof(BihNode), 12u);
  EXPECT_EQ(sizeof(SbihNode), 32u);
  EXPECT_EQ(sizeof(Sbih2Node), 64u);
  EXPECT_EQ(sizeof(Sbih2NodeW<8>), 128u);
  EXPECT_EQ(sizeof(Sbih2NodeW<16>), 256u);
  EXPECT_EQ(sizeof(KdNode), 8u);
}

TEST(Sbvh, Invariants) { check_structure<Sbvh>(128, true, true); }
TEST(Bvh8, Invariants) { check_structure<Bvh8>(256, true, true); }
TEST(Bih, Invariants) { check_structure<Bih>(12, true, true); }
TEST(Sbih, Invariants) { check_structure<Sbih>(32, true, true); }
TEST(Sbih2, Invariants) { check_structure<Sbih2>(64, true, true); }
TEST(KdTree, Invariants) { check_structure<KdTree>(8, false, false); }
TEST(Sbih, InvariantsForTheOtherSplits) {
  for (FourWaySplit r : {FourWaySplit::optimal, FourWaySplit::interval, FourWaySplit::visit, FourWaySplit::wide, FourWaySplit::binary})
    check_structure<Sbih>(32, true, true, r);
}
TEST(Sbih2, InvariantsForTheOtherSplits) {
  for (FourWaySplit r : {FourWaySplit::optimal, FourWaySplit::interval, FourWaySplit::visit, FourWaySplit::wide, FourWaySplit::binary})
    check_structure<Sbih2>(64, true, true, r);
}
TEST(Sbih, InvariantsWithSahLeaves) { check_structure<Sbih>(32, true, true, FourWaySplit::interval, true); }
TEST(Sbih2, InvariantsWithSahLeaves) {
  check_structure<Sbih2>(64, true, true, FourWaySplit::interval, true);
  check_structure<Sbih2>(64, true, true, FourWaySplit::wide, true);
}
// --leaf-layout index: the same invariants, ids only in the leaves, before
// and after refit (the kd-tree, which refits by rebuilding, on its build).
TEST(LeafLayoutIndex, Invariants) {
  check_structure<Bih>(12, true, true, FourWaySplit::visit, false, LeafLayout::index);
  check_structure<Sbih>(32, true, true, FourWaySplit::visit, false, LeafLayout::index);
  check_structure<Sbih2>(64, true, true, FourWaySplit::wide, false, LeafLayout::index);
  check_structure<Sbih2x8>(128, true, true, FourWaySplit::wide, false, LeafLayout::index);
  check_structure<KdTree>(8, false, false, FourWaySplit::visit, false, LeafLayout::index);
}

// The wide interval hierarchies under every rule (the thesis's applied
// recursively for 8 and 16 groups) and with SAH leaves.
TEST(Sbih2x8, InvariantsForEveryRule) {
  for (FourWaySplit r : {FourWaySplit::thesis, FourWaySplit::optimal, FourWaySplit::interval, FourWaySplit::wide, FourWaySplit::binary})
    check_structure<Sbih2x8>(128, true, true, r);
  check_structure<Sbih2x8>(128, true, true, FourWaySplit::interval, true);
}
TEST(Sbih2x16, InvariantsForEveryRule) {
  for (FourWaySplit r : {FourWaySplit::thesis, FourWaySplit::optimal, FourWaySplit::interval, FourWaySplit::wide, FourWaySplit::binary})
    check_structure<Sbih2x16>(256, true, true, r);
  check_structure<Sbih2x16>(256, true, true, FourWaySplit::interval, true);
}

// SAH leaves reach the builder: on a closed mesh, nodes of at most max_leaf
// triangles go on splitting where the SAH says so, so rays test fewer
// triangles (and visit more nodes) than with the thesis's leaves.
/// The closest-hit stats of one ray through each pixel centre of `camera` (32 x 32).
TraversalStats trace_camera(const Accel& s, const PinholeCamera& camera) {
  TraversalStats stats;
  for (int y = 0; y < 32; ++y)
    for (int x = 0; x < 32; ++x) {
      Ray ray = camera.ray(static_cast<float>(x) + 0.5f, static_cast<float>(y) + 0.5f);
      Hit hit;
      s.intersect(ray, hit, &stats);
    }
  return stats;
}

TEST(FourWaySplit, SahLeavesSplitSmallNodesAndTestFewerTriangles) {
  const Scene mesh = make_closed_mesh("icosphere", 5);
  const FrameData f(mesh, 0);
  const PinholeCamera camera(mesh.camera_at(0), 32, 32);
  auto tested = [&](bool sah_leaves, std::size_t& nodes) {
    BuildConfig c;
    c.sah_leaves = sah_leaves;
    Sbih2 s;
    s.build(f.view(), c);
    nodes = s.node_count();
    const TraversalStats stats = trace_camera(s, camera);
    return stats.tris_tested;
  };
  std::size_t nodes_thesis = 0, nodes_sah = 0;
  const auto tris_thesis = tested(false, nodes_thesis), tris_sah = tested(true, nodes_sah);
  EXPECT_GT(nodes_sah, nodes_thesis);
  EXPECT_LT(tris_sah, tris_thesis);
}

// The four rules are four trees (the option reaches the builder), and on a
// closed mesh the interval rule, which prices what an interval node's child
// really bounds, makes camera rays test fewer triangles than the thesis's.
// The visit rule, which charges each child a visit, fills fewer slots per
// node than interval (on 8-wide nodes, where interval cuts thin slabs), and
// tests fewer triangles than the thesis's rule too.
TEST(FourWaySplit, TheRulesBuildDifferentTreesAndTheIntervalRuleTestsFewerTrianglesOnAClosedMesh) {
  const Scene mesh = make_closed_mesh("icosphere", 5);
  const FrameData f(mesh, 0);
  const PinholeCamera camera(mesh.camera_at(0), 32, 32);
  std::vector<double> tests_per_ray, slots_per_node;
  std::vector<AlignedVector<Sbih2Node>> nodes;
  for (FourWaySplit r : {FourWaySplit::thesis, FourWaySplit::optimal, FourWaySplit::interval, FourWaySplit::visit, FourWaySplit::wide,
                         FourWaySplit::binary}) {
    BuildConfig c;
    c.split = r;
    Sbih2x8 wide;
    wide.build(f.view(), c);
    std::size_t filled = 0;
    for (const auto& n : wide.nodes())
      for (int k = 0; k < 8; ++k) filled += !n.is_leaf(k) || n.packs(k) > 0;
    slots_per_node.push_back(static_cast<double>(filled) / static_cast<double>(wide.node_count()));
    Sbih2 s;
    s.build(f.view(), c);
    const TraversalStats stats = trace_camera(s, camera);
    tests_per_ray.push_back(static_cast<double>(stats.tris_tested) / static_cast<double>(stats.rays));
    nodes.push_back(s.nodes());
  }
  auto same = [](const AlignedVector<Sbih2Node>& a, const AlignedVector<Sbih2Node>& b) {
    return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(Sbih2Node)) == 0;
  };
  EXPECT_FALSE(same(nodes[0], nodes[1])) << "optimal built the thesis's tree";
  EXPECT_FALSE(same(nodes[0], nodes[2])) << "interval built the thesis's tree";
  EXPECT_FALSE(same(nodes[1], nodes[2])) << "interval built optimal's tree";
  EXPECT_FALSE(same(nodes[2], nodes[3])) << "visit built interval's tree";
  EXPECT_FALSE(same(nodes[0], nodes[5])) << "binary built the thesis's tree";
  EXPECT_LT(tests_per_ray[4], tests_per_ray[0]) << "triangle tests per ray: wide " << tests_per_ray[4] << ", thesis " << tests_per_ray[0];
  EXPECT_LT(tests_per_ray[2], tests_per_ray[0]) << "triangle tests per ray: interval " << tests_per_ray[2] << ", thesis " << tests_per_ray[0];
  EXPECT_LT(tests_per_ray[3], tests_per_ray[0]) << "triangle tests per ray: visit " << tests_per_ray[3] << ", thesis " << tests_per_ray[0];
  EXPECT_LT(slots_per_node[3], slots_per_node[2]) << "filled slots per 8-wide node: visit " << slots_per_node[3] << ", interval " << slots_per_node[2];
}

// The wide rule gives the references wider than half a node's box on its
// axis a group of their own. The marbles lie on a floor of two triangles as
// wide as the scene, inside walls: with `visit` the floor widens the interval
// of whichever group holds it, so camera rays enter more nodes and test more
// triangles than with `wide`, for sbih and sbih2 (and the trees differ).
TEST(FourWaySplit, TheWideRuleGroupsTheFloorApartAndTestsFewerTriangles) {
  MarblesParams p;
  p.marbles = 64;
  p.frames = 40;
  const Scene scene = make_marbles(p);
  const FrameData f(scene, 39);
  const PinholeCamera camera(scene.camera_at(39), 32, 32);
  auto traced = [&](auto s, FourWaySplit rule) {
    BuildConfig c;
    c.split = rule;
    s.build(f.view(), c);
    return trace_camera(s, camera);
  };
  const TraversalStats sbih_visit = traced(Sbih{}, FourWaySplit::visit), sbih_wide = traced(Sbih{}, FourWaySplit::wide);
  const TraversalStats sbih2_visit = traced(Sbih2{}, FourWaySplit::visit), sbih2_wide = traced(Sbih2{}, FourWaySplit::wide);
  EXPECT_LT(sbih_wide.tris_tested, sbih_visit.tris_tested);
  EXPECT_LT(sbih_wide.nodes_visited, sbih_visit.nodes_visited);
  EXPECT_LT(sbih2_wide.tris_tested, sbih2_visit.tris_tested);
  EXPECT_LT(sbih2_wide.nodes_visited, sbih2_visit.nodes_visited);
  std::printf("camera rays, marbles: sbih tris %zu -> %zu, nodes %zu -> %zu; sbih2 tris %zu -> %zu, nodes %zu -> %zu (visit -> wide)\n",
              static_cast<std::size_t>(sbih_visit.tris_tested), static_cast<std::size_t>(sbih_wide.tris_tested),
              static_cast<std::size_t>(sbih_visit.nodes_visited), static_cast<std::size_t>(sbih_wide.nodes_visited),
              static_cast<std::size_t>(sbih2_visit.tris_tested), static_cast<std::size_t>(sbih2_wide.tris_tested),
              static_cast<std::size_t>(sbih2_visit.nodes_visited), static_cast<std::size_t>(sbih2_wide.nodes_visited));
}

TEST(Sbvh, CollapsesToAboutAQuarterOfTheBinaryNodes) {
  const Scene s = make_random_triangles(20000, 7);
  const FrameData f(s, 0);
  Sbvh q;
  q.build(f.view(), BuildConfig{});
  auto bvh = make_accel("bvh");
  bvh->build(f.view(), BuildConfig{});
  const double inner_binary = static_cast<double>(bvh->node_count()) / 2;  // about half the nodes are leaves
  EXPECT_LT(static_cast<double>(q.node_count()), 0.75 * inner_binary);
  EXPECT_GT(static_cast<double>(q.node_count()), 0.25 * inner_binary);
}

/// collapse_wide: every binary node is a slot of one wide node or adopted
/// by one; each wide node adopts count - 1 binary inner nodes (its own root
/// included); and the largest child is adopted first, so every adopted node
/// (below the wide node's root) is at least as large as any inner slot left.
TEST(WideCollapse, AdoptsTheLargestChildFirstAndCoversTheBinaryTree) {
  const Scene s = make_random_triangles(20000, 7);
  const FrameData f(s, 0);
  BuildConfig c;
  c.max_leaf = 4;
  BinaryTree tree;
  build_binned_sah(make_prim_refs(f.view()), c, tree);
  WideTree<8> wide;
  collapse_wide(tree, wide);
  ASSERT_FALSE(wide.nodes.empty());
  std::vector<std::uint32_t> root_of(wide.nodes.size(), kInvalidId);
  root_of[0] = 0;
  std::vector<int> seen(tree.nodes.size(), 0);
  std::size_t inner_binary = 0;
  for (const BvhNode& n : tree.nodes) inner_binary += n.is_leaf() ? 0 : 1;
  for (std::size_t k = 0; k < wide.nodes.size(); ++k) {
    const auto& w = wide.nodes[k];
    ASSERT_NE(root_of[k], kInvalidId) << "wide node " << k << " has a parent before it";
    std::vector<std::uint32_t> slots;
    float smallest_adopted = kInfinity, largest_inner_slot = 0;
    for (int c2 = 0; c2 < w.count; ++c2) {
      slots.push_back(w.child[c2].bin);
      const BvhNode& b = tree.nodes[w.child[c2].bin];
      EXPECT_EQ(b.is_leaf(), w.child[c2].wide == kInvalidId);
      if (!b.is_leaf()) {
        ASSERT_GT(w.child[c2].wide, k) << "children follow their parents";
        root_of[w.child[c2].wide] = w.child[c2].bin;
        largest_inner_slot = std::max(largest_inner_slot, b.bounds.half_area());
      }
    }
    // Walk the binary subtree from the wide node's root down to its slots.
    std::vector<std::uint32_t> walk = {root_of[k]};
    int adopted = 0, reached = 0;
    while (!walk.empty()) {
      const std::uint32_t b = walk.back();
      walk.pop_back();
      if (std::find(slots.begin(), slots.end(), b) != slots.end() && !(b == root_of[k] && w.count > 1)) {
        ++reached;
        ++seen[b];
        continue;
      }
      ASSERT_FALSE(tree.nodes[b].is_leaf()) << "a binary leaf that is no slot";
      ++adopted;
      if (b != root_of[k]) smallest_adopted = std::min(smallest_adopted, tree.nodes[b].bounds.half_area());
      walk.push_back(tree.nodes[b].first);
      walk.push_back(tree.nodes[b].first + 1);
    }
    EXPECT_EQ(reached, w.count);
    EXPECT_EQ(adopted, w.count - 1);
    EXPECT_LE(largest_inner_slot, smallest_adopted) << "wide node " << k;
  }
  for (std::size_t b = 1; b < tree.nodes.size(); ++b) {
    if (tree.nodes[b].is_leaf()) {
      EXPECT_EQ(seen[b], 1) << "binary leaf " << b;
    }
  }
  // Each wide node adopts up to seven binary inner nodes, and at least one.
  EXPECT_GE(static_cast<double>(wide.nodes.size()), static_cast<double>(inner_binary) / 7);
  EXPECT_LE(wide.nodes.size(), inner_binary);
}

/// SlotOrder::most_prims_first: each wide node holds the same slots as the
/// collapse's order gives it, sorted by the triangles below them, most first
/// (equal counts in the collapse's order).
TEST(WideCollapse, MostPrimsFirstSortsEachNodesSlotsByTriangles) {
  const Scene s = make_random_triangles(20000, 9);
  const FrameData f(s, 0);
  BinaryTree tree;
  build_binned_sah(make_prim_refs(f.view()), BuildConfig{}, tree);
  WideTree<8> plain, sorted;
  collapse_wide(tree, plain);
  collapse_wide(tree, sorted, SlotOrder::most_prims_first);
  ASSERT_EQ(plain.nodes.size(), sorted.nodes.size());
  std::vector<std::uint32_t> below(tree.nodes.size());
  for (std::size_t i = tree.nodes.size(); i-- > 0;) {
    const BvhNode& b = tree.nodes[i];
    below[i] = b.is_leaf() ? b.count : below[b.first] + below[b.first + 1];
  }
  ASSERT_EQ(below[0], 20000u);
  // Wide nodes are numbered in a different order: match them by their slots.
  std::map<std::vector<std::uint32_t>, std::vector<std::uint32_t>> by_set;
  for (const auto& w : plain.nodes) {
    std::vector<std::uint32_t> slots(static_cast<std::size_t>(w.count));
    for (int c = 0; c < w.count; ++c) slots[static_cast<std::size_t>(c)] = w.child[c].bin;
    std::vector<std::uint32_t> key = slots;
    std::sort(key.begin(), key.end());
    std::stable_sort(slots.begin(), slots.end(), [&](auto a, auto b) { return below[a] > below[b]; });
    by_set[key] = slots;
  }
  std::size_t unsorted_before = 0;
  for (const auto& w : plain.nodes) {
    for (int c = 1; c < w.count; ++c) unsorted_before += below[w.child[c - 1].bin] < below[w.child[c].bin];
  }
  EXPECT_GT(unsorted_before, 0u) << "the collapse's own order is already sorted: the test shows nothing";
  for (std::size_t k = 0; k < sorted.nodes.size(); ++k) {
    const auto& w = sorted.nodes[k];
    std::vector<std::uint32_t> slots(static_cast<std::size_t>(w.count));
    for (int c = 0; c < w.count; ++c) {
      slots[static_cast<std::size_t>(c)] = w.child[c].bin;
      if (w.child[c].wide != kInvalidId) {
        ASSERT_GT(w.child[c].wide, k);
        ASSERT_LT(w.child[c].wide, sorted.nodes.size());
      }
    }
    std::vector<std::uint32_t> key = slots;
    std::sort(key.begin(), key.end());
    ASSERT_TRUE(by_set.count(key)) << "wide node " << k << " has slots no node of the plain collapse has";
    EXPECT_EQ(slots, by_set[key]) << "wide node " << k;
  }
}

/// SlotOrder::most_cover_last: each wide node holds the plain collapse's
/// slots, sorted by n * A / a (n triangles of summed area a below a slot
/// whose box has half area A), largest first; a slot over degenerate
/// triangles only comes last. Keys are recomputed here in double precision
/// from the triangles themselves, so neighbours may tie within rounding.
TEST(WideCollapse, MostCoverLastSortsEachNodesSlotsByTestsPerCover) {
  Scene s = make_random_triangles(20000, 11);
  // A few zero-area triangles (all three corners on one point).
  for (std::size_t t = 0; t < 40; ++t) {
    const std::uint32_t v = s.indices[3 * t * 97];
    s.indices[3 * t * 97 + 1] = v;
    s.indices[3 * t * 97 + 2] = v;
  }
  const FrameData f(s, 0);
  std::vector<PrimRef> refs;
  AlignedVector<float> areas;
  make_prim_refs(f.view(), 1, refs, nullptr, &areas);
  ASSERT_EQ(areas.size(), f.view().triangle_count());
  BinaryTree tree;
  build_binned_sah(refs, BuildConfig{}, tree);
  WideTree<8> plain, cover, by_prims;
  collapse_wide(tree, plain);
  collapse_wide(tree, by_prims, SlotOrder::most_prims_first);
  collapse_wide(tree, cover, SlotOrder::most_cover_last, areas);
  EXPECT_THROW(collapse_wide(tree, cover, SlotOrder::most_cover_last), Error) << "no areas given";
  collapse_wide(tree, cover, SlotOrder::most_cover_last, areas);
  ASSERT_EQ(plain.nodes.size(), cover.nodes.size());
  std::vector<double> n(tree.nodes.size()), a(tree.nodes.size());
  for (std::size_t i = tree.nodes.size(); i-- > 0;) {
    const BvhNode& b = tree.nodes[i];
    if (b.is_leaf()) {
      for (std::uint32_t k = 0; k < b.count; ++k) {
        const Triangle t = f.view().triangle(tree.prim_ids[b.first + k]);
        const Vec3 e1f = t.p1 - t.p0, e2f = t.p2 - t.p0;
        const double e1[3] = {e1f.x, e1f.y, e1f.z}, e2[3] = {e2f.x, e2f.y, e2f.z};
        const double cx = e1[1] * e2[2] - e1[2] * e2[1], cy = e1[2] * e2[0] - e1[0] * e2[2],
                     cz = e1[0] * e2[1] - e1[1] * e2[0];
        a[i] += 0.5 * std::sqrt(cx * cx + cy * cy + cz * cz);
      }
      n[i] = b.count;
    } else {
      a[i] = a[b.first] + a[b.first + 1];
      n[i] = n[b.first] + n[b.first + 1];
    }
  }
  auto key = [&](std::uint32_t bin) {
    return a[bin] > 0 ? n[bin] * static_cast<double>(tree.nodes[bin].bounds.half_area()) / a[bin]
                      : std::numeric_limits<double>::infinity();
  };
  std::set<std::vector<std::uint32_t>> plain_sets;
  for (const auto& w : plain.nodes) {
    std::vector<std::uint32_t> slots(static_cast<std::size_t>(w.count));
    for (int c = 0; c < w.count; ++c) slots[static_cast<std::size_t>(c)] = w.child[c].bin;
    std::sort(slots.begin(), slots.end());
    plain_sets.insert(slots);
  }
  std::size_t differs_from_prims = 0;
  std::set<std::vector<std::uint32_t>> prims_orders;
  for (const auto& w : by_prims.nodes) {
    std::vector<std::uint32_t> slots(static_cast<std::size_t>(w.count));
    for (int c = 0; c < w.count; ++c) slots[static_cast<std::size_t>(c)] = w.child[c].bin;
    prims_orders.insert(slots);
  }
  for (std::size_t k = 0; k < cover.nodes.size(); ++k) {
    const auto& w = cover.nodes[k];
    std::vector<std::uint32_t> slots;
    for (int c = 0; c < w.count; ++c) {
      slots.push_back(w.child[c].bin);
      if (c > 0) {
        const double before = key(w.child[c - 1].bin), here = key(w.child[c].bin);
        EXPECT_TRUE(before >= here * (1 - 1e-5)) << "wide node " << k << " slot " << c << ": " << before << " < " << here;
      }
      if (w.child[c].wide != kInvalidId) {
        ASSERT_GT(w.child[c].wide, k);
        ASSERT_LT(w.child[c].wide, cover.nodes.size());
      }
    }
    differs_from_prims += prims_orders.count(slots) == 0;
    std::sort(slots.begin(), slots.end());
    EXPECT_TRUE(plain_sets.count(slots)) << "wide node " << k << " has slots no node of the plain collapse has";
  }
  EXPECT_GT(differs_from_prims, 0u) << "the order is most_prims_first's everywhere: the test shows nothing";
}

/// A saved wide BVH whose empty slot claims packs is refused: kEmptySlot has
/// the leaf bit, so a ray with NaN slab distances would test those packs.
template <class S>
void empty_slot_with_packs_is_refused() {
  const Scene scene = make_random_triangles(300, 5);
  const FrameData f(scene, 0);
  S s;
  s.build(f.view(), BuildConfig{});
  BlobWriter w;
  s.save(w);
  std::string bytes = w.data();
  using Node = typename std::decay_t<decltype(s.nodes())>::value_type;
  std::size_t at = 0;
  for (std::size_t k = 0; k < s.nodes().size() && !at; ++k)
    for (int c = 0; c < kSlots<Node> && !at; ++c)
      if (s.nodes()[k].child[c] == Node::kEmptySlot)
        at = sizeof(std::uint64_t) + k * sizeof(Node) + offsetof(Node, packs) + static_cast<std::size_t>(c) * sizeof(std::uint16_t);
  ASSERT_NE(at, 0u) << "the tree has an empty slot";
  {
    BlobReader in(bytes, "good.ats");
    S t;
    EXPECT_NO_THROW(t.load(in, BuildConfig{}, f.view()));
  }
  bytes[at] = 1;
  BlobReader in(bytes, "slot.ats");
  S t;
  try {
    t.load(in, BuildConfig{}, f.view());
    ADD_FAILURE() << "an empty slot with packs was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("slot has packs"), std::string::npos) << e.what();
  }
}

TEST(Sbvh, AnEmptySlotWithPacksIsRefused) { empty_slot_with_packs_is_refused<Sbvh>(); }
TEST(Bvh8, AnEmptySlotWithPacksIsRefused) { empty_slot_with_packs_is_refused<Bvh8>(); }

TEST(KdTree, RefitRebuildsAndReportsNoRefit) {
  MarblesParams p;
  p.marbles = 5;
  p.frames = 3;
  const Scene s = make_marbles(p);
  KdTree k;
  EXPECT_FALSE(k.supports_refit());
  k.build(FrameData(s, 0).view(), BuildConfig{});
  const FrameData f2(s, 2);
  k.refit(f2.view());
  check(k, f2.view(), BuildConfig{}, false, 8);
}

TEST(KdTree, IdenticalTrianglesEndInALeafQuickly) {
  const Scene s = scene_from_triangles(std::vector<Triangle>(20000, Triangle{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}));
  KdTree k;
  k.build(FrameData(s, 0).view(), BuildConfig{});
  EXPECT_LE(k.references(), 20000u * 4) << "no unbounded duplication";
}

}  // namespace
}  // namespace atracer::test
