// Invariants of each structure: node sizes, every triangle referenced exactly
// once (the kd-tree: at least once), planes and boxes that bound what lies
// below them (so the clipped intervals of the traversal nest), leaf sizes
// within mlt, and memory as documented; before and after refit.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <cmath>

#include "atracer/accel/bih/bih.h"
#include "atracer/accel/bvh8/bvh8.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/accel/common/slot_nodes.h"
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
