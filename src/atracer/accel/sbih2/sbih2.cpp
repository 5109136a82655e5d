#include "atracer/accel/sbih2/sbih2.h"

#include <cstdio>

#include "atracer/accel/common/interval.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/accel/common/tree_check.h"
#include "atracer/util/error.h"

namespace atracer {

template <int K>
void Sbih2T<K>::build(const SceneView& scene, const BuildConfig& config) {
  take_config(config);
  const std::size_t n = scene.triangle_count();
  make_prim_refs(scene, config.threads, scratch_.prims, scratch_.copy_for(scene));
  FourWayTree& tree = tree_scratch_;
  build_four_way_sah(scratch_.prims, config, tree, K);
  nodes_.clear();
  tris_.clear(config.watertight, indexed_leaves(config));
  leaves_ = 0;
  depth_ = tree.depth;
  root_leaf_ = false;
  if (tree.nodes.empty()) return;
  box_ = tree.nodes[0].bounds;
  nodes_.reserve(tree.nodes.size() / 4 + 1);
  tris_.reserve(n, tree.leaves);
  auto set_leaf = [&](Node& s, int c, const FourWayNode& f, int axis) {
    // The packs are filled after the conversion, in parallel (fill_later);
    // sweep() then sets every plane from their boxes.
    s.ref[c] = tris_.add_leaf_later(tree.prim_ids.data() + f.first, f.count);
    s.count[c] = PackedTriangles<Base::kPackWidth>::packs_for(f.count) + 1;
    s.min[c] = f.count == 0 ? kInfinity : f.bounds.lo[axis];
    s.max[c] = f.count == 0 ? -kInfinity : f.bounds.hi[axis];
    if (f.count) ++leaves_;
  };
  nodes_.emplace_back();
  if (tree.nodes[0].is_leaf()) {
    // One leaf: node 0 holds it in slot 0 and empty slots elsewhere (axis 0).
    root_leaf_ = true;
    Node& s = nodes_[0];
    const FourWayNode empty;
    set_leaf(s, 0, tree.nodes[0], 0);
    s.min[0] = -kInfinity;
    s.max[0] = kInfinity;
    for (int c = 1; c < K; ++c) set_leaf(s, c, empty, 0);
    tris_.fill_later(scene, threads_, scratch_.copy());
    sweep();
    return;
  }
  struct Task { std::uint32_t tree_node, node; };
  std::vector<Task> stack;
  stack.reserve(K * kFourWayMaxDepth);
  stack.push_back({0, 0});
  while (!stack.empty()) {
    const Task t = stack.back();
    stack.pop_back();
    const FourWayNode& f = tree.nodes[t.tree_node];
    const int a = f.axis;
    for (int c = 0; c < K; ++c) {
      const FourWayNode& child = tree.nodes[f.child + c];
      if (child.is_leaf()) {
        set_leaf(nodes_[t.node], c, child, a);
      } else {
        const auto index = static_cast<std::uint32_t>(nodes_.size());
        nodes_.emplace_back();
        Node& s = nodes_[t.node];
        s.ref[c] = index;
        s.count[c] = 0;
        s.min[c] = child.bounds.lo[a];
        s.max[c] = child.bounds.hi[a];
        stack.push_back({f.child + static_cast<std::uint32_t>(c), index});
      }
    }
    nodes_[t.node].count[0] |= static_cast<std::uint32_t>(a) << 30;
  }
  tris_.fill_later(scene, threads_, scratch_.copy());
  sweep();  // the SAH cost (the planes it writes are those the build wrote)
}

template <int K>
void Sbih2T<K>::sweep() {
  SahSum sah{cost_traversal_, cost_intersect_};
  box_ = sweep_reverse<K>(
      nodes_.size(), this->node_boxes_, sah, [](std::uint32_t) { return true; },
      [&](std::uint32_t k, int c, BBox& box) {
        const Node& node = nodes_[k];
        if (!node.is_leaf(c)) return node.ref[c];
        box = tris_.leaf_bounds(node.ref[c], node.packs(c));
        sah.leaf(box, node.packs(c) * kPackWidth);
        return kLeafChild;
      },
      [&](std::uint32_t k, int c, const BBox& box) {
        if (root_leaf_ && c == 0) return;  // a root leaf's slot spans everything
        Node& node = nodes_[k];
        const std::uint32_t a = node.axis();
        node.min[c] = box.empty() ? kInfinity : box.lo[a];
        node.max[c] = box.empty() ? -kInfinity : box.hi[a];
      });
  sah_cost_ = sah.cost(box_);
}

template <int K>
void Sbih2T<K>::save(BlobWriter& out) const {
  save_tree(out, true);
  out.flag(root_leaf_);
}

template <int K>
void Sbih2T<K>::load(BlobReader& in, const BuildConfig& config, const SceneView& view) {
  load_tree(in, config, view, true, "the SBIH2 nodes");
  root_leaf_ = in.flag("the root-leaf flag");
  if (root_leaf_ && nodes_.size() != 1) throw in.corrupt("an SBIH2 root leaf with " + std::to_string(nodes_.size()) + " nodes");
  // The saved leaf count is the build's: the slots with triangles.
  const unsigned node_depth =
      this->check_loaded_tree(in, view.triangle_count(), "a SBIH2", kFourWayMaxDepth, TriangleRefs::once,
                              /*empty_leaves_count=*/false, [&](std::uint32_t k, auto& leaves, auto&& child) {
                                const Node& node = nodes_[k];
                                if (node.axis() > 2) throw in.corrupt("an SBIH2 node has axis 3");
                                for (int c = 0; c < K; ++c) {
                                  if (c > 0 && (node.count[c] & ~Node::kCountMask)) throw in.corrupt("an SBIH2 slot has stray flag bits");
                                  if (node.is_leaf(c)) {
                                    if (node.ref[c] >= 0x80000000u) throw in.corrupt("an SBIH2 leaf's first pack is too large");
                                    leaves.leaf(node.ref[c], node.packs(c));
                                  } else {
                                    child(node.ref[c]);
                                  }
                                }
                              })
          .depth;
  // depth_ counts the leaf level too, as the 4-way tree does: the node depth plus one below a root with slots.
  depth_ = nodes_.empty() ? 0 : root_leaf_ ? 1 : node_depth + 1;
}

template <int K>
template <bool AnyHit, bool Watertight>
bool Sbih2T<K>::traverse(TraceRay<AnyHit>& ray, Hit* hit, TraversalStats* stats) const {
  using F = simd::vfloat<K>;
  // Entries are child slots: a node index, or with bit 31 set a leaf slot's first pack (aux: its packs).
  constexpr std::uint32_t kLeafEntry = 0x80000000u;
  return traverse_intervals<AnyHit, Watertight, kStackSize + 4>(
      nodes_.empty(), box_, tris_, ray, hit, stats,
      [this](const RayPrecomp& rp, IntervalEntry& cur, IntervalEntry* stack, unsigned& sp) ATRACER_INLINE_LAMBDA {
        if (cur.ref & kLeafEntry) return IntervalStep::leaf(cur.ref & ~kLeafEntry, cur.aux);
        const Node& node = nodes_[cur.ref];
        const auto a = static_cast<int>(node.axis());
        F ctn, ctf;
        const unsigned hits = clip_intervals<Watertight>(F::load(node.min), F::load(node.max), rp, a, cur.tn, cur.tf, ctn, ctf);
        return descend_ordered<K>(hits, rp.sign[a] != 0, ctn, ctf, cur, stack, sp, [&](int c, IntervalEntry& e) ATRACER_INLINE_LAMBDA {
          const bool leaf = node.is_leaf(c);
          e.ref = node.ref[c] | (leaf ? kLeafEntry : 0u);
          e.aux = leaf ? node.packs(c) : 0u;  // an empty slot tests no packs
        });
      });
}

template <int K>
std::string Sbih2T<K>::describe() const {
  char buf[256];
  std::snprintf(buf, sizeof buf,
                "%s (shallow %d-wide BIH, leaves in parents): %zu-byte nodes, %zu nodes, %zu leaves in slots, depth %u, %zu packs of %d",
                name().c_str(), K, sizeof(Node), nodes_.size(), leaves_, depth_, tris_.pack_count(), Base::kPackWidth);
  return buf;
}

template class Sbih2T<4>;
template class Sbih2T<8>;
template class Sbih2T<16>;
ATRACER_TRAVERSAL_INSTANCES(Sbih2T<4>);
ATRACER_TRAVERSAL_INSTANCES(Sbih2T<8>);
ATRACER_TRAVERSAL_INSTANCES(Sbih2T<16>);

}  // namespace atracer
