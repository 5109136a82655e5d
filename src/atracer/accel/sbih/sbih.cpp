#include "atracer/accel/sbih/sbih.h"

#include <cstdio>

#include "atracer/accel/common/interval.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/accel/common/tree_check.h"
#include "atracer/util/error.h"

namespace atracer {

void Sbih::build(const SceneView& scene, const BuildConfig& config) {
  take_config(config);
  const std::size_t n = scene.triangle_count();
  make_prim_refs(scene, config.threads, scratch_.prims, scratch_.copy_for(scene));
  FourWayTree& tree = tree_scratch_;
  build_four_way_sah(scratch_.prims, config, tree);
  nodes_.assign(tree.nodes.size(), SbihNode{});
  tris_.clear(config.watertight, indexed_leaves(config));
  tris_.reserve(n, tree.leaves);
  leaves_ = tree.leaves;
  depth_ = tree.depth;
  box_ = tree.nodes.empty() ? BBox{} : tree.nodes[0].bounds;
  // Same indices as the canonical tree: children follow their parents.
  for (std::size_t k = 0; k < tree.nodes.size(); ++k) {
    const FourWayNode& f = tree.nodes[k];
    SbihNode& s = nodes_[k];
    if (f.is_leaf()) {
      s.ref = tris_.add_leaf_later(tree.prim_ids.data() + f.first, f.count);  // filled below, in parallel
      s.data = SbihNode::kLeafBit | PackedTriangles<kPackWidth>::packs_for(f.count);
      for (int c = 0; c < 3; ++c) s.min[c] = s.max[c] = 0.0f;
      continue;
    }
    const auto a = static_cast<std::size_t>(f.axis);
    s.ref = f.child;
    s.data = static_cast<std::uint32_t>(f.axis);
    for (int c = 0; c < 3; ++c) {
      s.min[c] = tree.nodes[f.child + c + 1].bounds.lo[a];
      s.max[c] = tree.nodes[f.child + c].bounds.hi[a];
    }
  }
  tris_.fill_later(scene, threads_, scratch_.copy());
  if (!nodes_.empty()) sweep();  // the SAH cost (the planes it writes are those the build wrote)
}

void Sbih::sweep() {
  SahSum sah{cost_traversal_, cost_intersect_};
  auto leaf_box = [&](const SbihNode& node) {
    const BBox box = tris_.leaf_bounds(node.ref, node.packs());
    sah.leaf(box, node.packs() * kPackWidth);
    return box;
  };
  if (nodes_[0].is_leaf()) {
    box_ = leaf_box(nodes_[0]);
  } else {
    box_ = sweep_reverse<4>(
        nodes_.size(), node_boxes_, sah, [&](std::uint32_t k) { return !nodes_[k].is_leaf(); },
        [&](std::uint32_t k, int c, BBox& box) {
          const std::uint32_t child = nodes_[k].ref + static_cast<std::uint32_t>(c);
          if (!nodes_[child].is_leaf()) return child;
          box = leaf_box(nodes_[child]);
          return kLeafChild;
        },
        [&](std::uint32_t k, int c, const BBox& box) {
          SbihNode& node = nodes_[k];
          const std::uint32_t a = node.axis();
          if (c >= 1) node.min[c - 1] = box.lo[a];
          if (c <= 2) node.max[c] = box.hi[a];
        });
  }
  sah_cost_ = sah.cost(box_);
}

void Sbih::save(BlobWriter& out) const {
  save_tree(out, true);
}

void Sbih::load(BlobReader& in, const BuildConfig& config, const SceneView& view) {
  load_tree(in, config, view, true, "the SBIH nodes");
  depth_ = check_loaded_tree(in, view.triangle_count(), "a SBIH", kFourWayMaxDepth, TriangleRefs::once, true,
                             [&](std::uint32_t k, auto& leaves, auto&& child) {
                               const SbihNode& node = nodes_[k];
                               if (node.is_leaf()) {
                                 leaves.leaf(node.ref, node.packs());
                               } else {
                                 if (node.data > 2) throw in.corrupt("an SBIH node has flags " + std::to_string(node.data));
                                 for (std::uint64_t c = 0; c < 4; ++c) child(node.ref + c);
                               }
                             })
               .depth;
}

template <bool AnyHit, bool Watertight>
bool Sbih::traverse(TraceRay<AnyHit>& ray, Hit* hit, TraversalStats* stats) const {
  using F = simd::vfloat<4>;
  // The root's implied box is the scene box; every child interval clips further.
  return traverse_intervals<AnyHit, Watertight, kStackSize>(
      nodes_.empty(), box_, tris_, ray, hit, stats,
      [this](const RayPrecomp& rp, IntervalEntry& cur, IntervalEntry* stack, unsigned& sp) ATRACER_INLINE_LAMBDA {
        const SbihNode& node = nodes_[cur.ref];
        if (node.is_leaf()) return IntervalStep::leaf(node.ref, node.packs());
        const auto a = static_cast<int>(node.axis());
        F lo, hi;
        lo.set(0, -kInfinity); lo.set(1, node.min[0]); lo.set(2, node.min[1]); lo.set(3, node.min[2]);
        hi.set(0, node.max[0]); hi.set(1, node.max[1]); hi.set(2, node.max[2]); hi.set(3, kInfinity);
        F ctn, ctf;
        const unsigned hits = clip_intervals<Watertight>(lo, hi, rp, a, cur.tn, cur.tf, ctn, ctf);
        return descend_ordered<4>(hits, rp.sign[a] != 0, ctn, ctf, cur, stack, sp, [&](int c, IntervalEntry& e) ATRACER_INLINE_LAMBDA {
          e.ref = node.ref + static_cast<std::uint32_t>(c);
        });
      });
}
ATRACER_TRAVERSAL_INSTANCES(Sbih);

std::string Sbih::describe() const {
  char buf[256];
  std::snprintf(buf, sizeof buf, "sbih (shallow 4-wide BIH): %zu-byte nodes, %zu nodes (%zu leaves), depth %u, %zu packs of %d",
                sizeof(SbihNode), nodes_.size(), leaves_, depth_, tris_.pack_count(), kPackWidth);
  return buf;
}

}  // namespace atracer
