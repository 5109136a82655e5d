#include "atracer/accel/bih/bih.h"

#include <algorithm>
#include <cstdio>
#include <numeric>

#include "atracer/accel/common/interval.h"
#include "atracer/accel/common/parallel_build.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/accel/common/tree_check.h"
#include "atracer/util/error.h"
#include "atracer/util/aligned.h"

namespace atracer {

void Bih::build(const SceneView& scene, const BuildConfig& config) {
  take_config(config);
  config.validate();
  const std::size_t n = scene.triangle_count();
  ATRACER_CHECK(n < (1u << 29), "too many triangles for the BIH node encoding");
  const unsigned threads = threads_;
  // The inputs in memory kept from the last build (BuildScratch).
  std::vector<PrimRef>& refs = scratch_.prims;
  reserve_huge(refs, n);  // a first build's faults by 2 MiB, not 4 KiB (12,000 of them at 1M triangles)
  refs.resize(n);
  std::uint32_t* const ids = BuildScratch::room<std::uint32_t>(scratch_.refs, n);
  // A triangle soup's triangles in id order too, for the pack fill (copy_for).
  AlignedVector<Triangle>* const copy = scratch_.copy_for(scene);
  if (copy) copy->resize(n);
  box_ = reduce_build_chunks(
      0, static_cast<std::uint32_t>(n), threads, BBox{},
      [&](std::uint32_t b, std::uint32_t e) {
        BBox box;
        for (std::uint32_t i = b; i < e; ++i) {
          const Triangle t = scene.triangle(i);
          const BBox bounds = conservative_bounds(t);
          refs[i] = {bounds, bounds.center()};
          if (copy) (*copy)[i] = t;
          ids[i] = i;
          box.extend(bounds);
        }
        return box;
      },
      [](BBox& acc, const BBox& b) { acc.extend(b); });
  nodes_.clear();
  tris_.clear(config.watertight, indexed_leaves(config));
  leaves_ = 0;
  depth_ = 0;
  if (n == 0) return;
  BihTree& tree = tree_scratch_;
  build_bih(refs.data(), ids, static_cast<std::uint32_t>(n), box_, config.max_leaf, threads, scratch_.tmp, tree);
  depth_ = tree.depth;
  ATRACER_CHECK(depth_ <= kStackSize, "BIH deeper than its traversal stack");

  // The encoding: 12-byte nodes in the tree's order; the leaves' packs, in
  // node order, filled in parallel.
  tris_.reserve(n, n / std::max(1u, config.max_leaf) + 1);
  reserve_huge(nodes_, tree.nodes.size());
  nodes_.resize(tree.nodes.size());
  for (std::size_t k = 0; k < tree.nodes.size(); ++k) {
    const BihBuildNode& b = tree.nodes[k];
    BihNode& node = nodes_[k];
    if (b.is_leaf()) {
      const std::uint32_t first = tris_.add_leaf_later(ids + b.index, b.count);
      node.word = (first << 2) | BihNode::kLeaf;
      node.clip[0] = std::bit_cast<float>(PackedTriangles<kPackWidth>::packs_for(b.count));
      node.clip[1] = 0;
      ++leaves_;
    } else {
      node.word = (b.index << 2) | b.axis;
      node.clip[0] = b.clip[0];
      node.clip[1] = b.clip[1];
    }
  }
  tris_.fill_later(scene, threads, scratch_.copy());
  sweep();  // the SAH cost (the planes it writes are those the build wrote)
}

void Bih::sweep() {
  // Each inner node takes its planes from its children's new bounds.
  SahSum sah{cost_traversal_, cost_intersect_};
  auto leaf_box = [&](const BihNode& node) {
    const BBox box = tris_.leaf_bounds(node.index(), node.packs());
    sah.leaf(box, node.packs() * kPackWidth);
    return box;
  };
  if (nodes_[0].is_leaf()) {
    box_ = leaf_box(nodes_[0]);
  } else {
    box_ = sweep_reverse<2>(
        nodes_.size(), node_boxes_, sah, [&](std::uint32_t k) { return !nodes_[k].is_leaf(); },
        [&](std::uint32_t k, int c, BBox& box) {
          const std::uint32_t child = nodes_[k].index() + static_cast<std::uint32_t>(c);
          if (!nodes_[child].is_leaf()) return child;
          box = leaf_box(nodes_[child]);
          return kLeafChild;
        },
        [&](std::uint32_t k, int c, const BBox& box) {
          BihNode& node = nodes_[k];
          const auto a = static_cast<int>(node.axis());
          if (c == 0) node.clip[0] = box.hi[a];
          else node.clip[1] = box.lo[a];
        });
  }
  sah_cost_ = sah.cost(box_);
}

void Bih::save(BlobWriter& out) const {
  save_tree(out, true);
}

void Bih::load(BlobReader& in, const BuildConfig& config, const SceneView& view) {
  load_tree(in, config, view, true, "the BIH nodes");
  depth_ = check_loaded_tree(in, view.triangle_count(), "a BIH", kStackSize, TriangleRefs::once, true,
                             [&](std::uint32_t k, auto& leaves, auto&& child) {
                               const BihNode& node = nodes_[k];
                               if (node.is_leaf()) {
                                 leaves.leaf(node.index(), node.packs());
                               } else {
                                 child(node.index());
                                 child(std::uint64_t{node.index()} + 1);
                               }
                             })
               .depth;
}

template <bool AnyHit, bool Watertight>
bool Bih::traverse(TraceRay<AnyHit>& ray, Hit* hit, TraversalStats* stats) const {
  return traverse_intervals<AnyHit, Watertight, kStackSize>(
      nodes_.empty(), box_, tris_, ray, hit, stats,
      [this](const RayPrecomp& rp, IntervalEntry& cur, IntervalEntry* stack, unsigned& sp) ATRACER_INLINE_LAMBDA {
        const BihNode& node = nodes_[cur.ref];
        if (node.is_leaf()) return IntervalStep::leaf(node.index(), node.packs());
        // Left child spans (-inf, clip0] on the axis, right child [clip1, inf):
        // moving up the axis the left child is near, and clip0 its exit plane.
        const int a = static_cast<int>(node.axis());
        const std::uint32_t left = node.index();
        return rp.sign[a] ? descend_two(rp, a, node.clip[1], node.clip[0], left + 1, left, cur, stack, sp)
                          : descend_two(rp, a, node.clip[0], node.clip[1], left, left + 1, cur, stack, sp);
      });
}
ATRACER_TRAVERSAL_INSTANCES(Bih);

std::string Bih::describe() const {
  char buf[256];
  std::snprintf(buf, sizeof buf, "bih (bounding interval hierarchy): %zu-byte nodes, %zu nodes (%zu leaves), depth %u, %zu packs of %d",
                sizeof(BihNode), nodes_.size(), leaves_, depth_, tris_.pack_count(), kPackWidth);
  return buf;
}

}  // namespace atracer
