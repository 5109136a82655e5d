#include "atracer/accel/bvh8/bvh8.h"

#include <algorithm>
#include <cstdio>

#include "atracer/accel/common/slot_nodes.h"
#include "atracer/util/error.h"

namespace atracer {
namespace {

constexpr int kW = Bvh8Node::kWidth;

/// Traversal stack: each level pushes at most kW - 1 entries, and the wide
/// tree is no deeper than the binary one.
constexpr unsigned kStackSize = (kW - 1) * kBinaryStackSize + 1;

}  // namespace

void Bvh8::build(const SceneView& scene, const BuildConfig& config) {
  take_config(config);
  make_prim_refs(scene, config.threads, scratch_.prims, scratch_.copy_for(scene));
  BinaryTree& tree = tree_scratch_;
  BuildConfig c = config;
  c.bins = std::max(c.bins, kMinBins);
  build_binned_sah(scratch_.prims, c, tree, &scratch_, LeafRule{kPackWidth});
  tris_.clear(config.watertight);
  collapse_wide(tree, wide_scratch_);
  encode(tree, wide_scratch_);
  sah_cost_ = 0;  // an empty scene's (sweep() sets it otherwise)
  if (nodes_.empty()) return;
  tris_.fill_later(scene, threads_, scratch_.copy());
  sweep();  // the SAH cost (the boxes it writes are those the encoding wrote)
}

void Bvh8::encode(const BinaryTree& tree, const WideTree<kW>& wide) {
  nodes_.clear();
  root_box_ = BBox{};
  leaves_ = 0;
  depth_ = wide.depth;
  if (wide.nodes.empty()) return;
  nodes_.resize(wide.nodes.size());
  tris_.reserve(tree.prim_ids.size(), tree.leaves);
  for (std::size_t k = 0; k < wide.nodes.size(); ++k) {
    const auto& w = wide.nodes[k];
    Bvh8Node q{};
    for (int c = 0; c < kW; ++c) {
      if (c >= w.count) {
        q.child[c] = Bvh8Node::kEmptySlot;
        set_slot_box(q, c, BBox{});
        continue;
      }
      const BvhNode& s = tree.nodes[w.child[c].bin];
      set_slot_box(q, c, s.bounds);
      if (s.is_leaf()) {
        // The packs are filled after the encoding, in parallel (fill_later).
        const std::uint32_t first = tris_.add_leaf_later(&tree.prim_ids[s.first], s.count);
        ATRACER_CHECK(first < Bvh8Node::kLeafBit && PackedTriangles<kPackWidth>::packs_for(s.count) <= 0xffffu,
                      "leaf does not fit the node encoding");
        q.child[c] = Bvh8Node::kLeafBit | first;
        q.packs[c] = static_cast<std::uint16_t>(PackedTriangles<kPackWidth>::packs_for(s.count));
        ++leaves_;
      } else {
        q.child[c] = w.child[c].wide;
      }
    }
    nodes_[k] = q;
  }
}

void Bvh8::refit(const SceneView& scene) {
  // An empty scene builds no nodes; its refit, like the others', has nothing to do.
  if (nodes_.empty()) {
    ATRACER_CHECK(scene.triangle_count() == 0, "refit needs the topology of the last build (refit before build?)");
    return;
  }
  tris_.refit(scene, threads_);
  sweep();
}

void Bvh8::sweep() {
  SahSum sah{cost_traversal_, cost_intersect_};
  root_box_ = sweep_slot_nodes(nodes_, tris_, sah);
  sah_cost_ = sah.cost(root_box_);
}

void Bvh8::save(BlobWriter& out) const {
  out.array(nodes_);
  tris_.save(out);
  out.pod<std::uint64_t>(leaves_);
}

void Bvh8::load(BlobReader& in, const BuildConfig& config, const SceneView& view) {
  const auto triangles = static_cast<std::uint32_t>(view.triangle_count());
  take_config(config);
  in.array(nodes_, "the BVH8 nodes");
  tris_.load(in, view, config.watertight);
  leaves_ = in.pod<std::uint64_t>("the leaf count");
  if (triangles && nodes_.empty()) throw in.corrupt("a BVH8 over triangles has no nodes");
  depth_ = check_tree(in, nodes_.size(), kBinaryStackSize, [&](std::uint32_t k, auto&& child) {
    check_slots(in, nodes_[k], tris_.pack_count(), "BVH8", child);
  });
  root_box_ = nodes_.empty() ? BBox{} : node_box(nodes_[0]);
}

template <bool AnyHit, bool Watertight>
bool Bvh8::traverse(Ray& ray, Hit* hit, TraversalStats* stats) const {
  using F = simd::vfloat<kW>;
  ATRACER_COUNT(stats, rays, 1);
  if (nodes_.empty()) return false;
  const RayPrecomp rp = box_ray<Watertight>(ray, root_box_);
  const LanesFor<kPackWidth, Watertight> lanes(ray);
  const F org_near[3] = {F::broadcast(rp.org_near.x), F::broadcast(rp.org_near.y), F::broadcast(rp.org_near.z)};
  const F org_far[3] = {F::broadcast(rp.org_far.x), F::broadcast(rp.org_far.y), F::broadcast(rp.org_far.z)};
  const F inv[3] = {F::broadcast(rp.inv_dir.x), F::broadcast(rp.inv_dir.y), F::broadcast(rp.inv_dir.z)};
  // The exit planes' factor with Ize's padding folded in: (hi - o) * (inv * pad)
  // has the same four roundings as ((hi - o) * inv) * pad, one multiply fewer per node.
  const F inv_far[3] = {F::broadcast(rp.inv_dir.x * kSlabPad), F::broadcast(rp.inv_dir.y * kSlabPad),
                        F::broadcast(rp.inv_dir.z * kSlabPad)};
  const int near_row[3] = {rp.sign[0], 2 + rp.sign[1], 4 + rp.sign[2]};
  const F tmin = F::broadcast(ray.tmin);
  float t_cull = ray.tmax * kCullPad;

  struct Entry { std::uint32_t ref; std::uint32_t packs; float t_near; };
  Entry stack[kStackSize];
  unsigned sp = 0;
  Entry cur{0, 0, ray.tmin};
  bool found = false;

  for (;;) {
    ATRACER_COUNT(stats, nodes_visited, 1);
    if (cur.ref & Bvh8Node::kLeafBit) {
      if (test_leaf<AnyHit>(tris_, cur.ref & ~Bvh8Node::kLeafBit, cur.packs, lanes, ray, hit, found, t_cull, stats))
        return true;
    } else {
      const Bvh8Node& q = nodes_[cur.ref];
      // Eight slab tests at once; a NaN distance (ray in a face plane) never wins min/max.
      F tn = tmin, tf = F::broadcast(t_cull);
      for (int a = 0; a < 3; ++a) {
        const F n = (F::load(q.bounds[near_row[a]]) - org_near[a]) * inv[a];
        const F f = (F::load(q.bounds[near_row[a] ^ 1]) - org_far[a]) * inv_far[a];
        tn = simd::max(n, tn);
        tf = simd::min(f, tf);
      }
      unsigned hits = (tn <= tf).bits();
      if (hits) {
        int c = simd::first_bit(hits);
        hits &= hits - 1;
        if (!hits) {  // one child: go on without the stack
          cur = {q.child[c], q.packs[c], tn[c]};
          continue;
        }
        if constexpr (AnyHit) {
          // Any hit needs no distance order: push the hit children but the
          // last and go on with the last (Embree's order). Measured on AO
          // rays against going on with the first: 0.80x -> 0.96x Embree on
          // kitchen (5.92 against 6.84 nodes per ray), 0.80x -> 0.87x on
          // sponza. Slots sorted by area either way, testing the hit leaves
          // first, or sorting by distance as closest hit does all measured
          // no better or worse.
          stack[sp++] = {q.child[c], q.packs[c], tn[c]};
          for (;;) {
            c = simd::first_bit(hits);
            hits &= hits - 1;
            if (!hits) break;
            stack[sp++] = {q.child[c], q.packs[c], tn[c]};
          }
          cur = {q.child[c], q.packs[c], tn[c]};
        } else {
          // Closest hit: the hit children sorted farthest first onto the
          // stack (insertion sort of at most eight); the nearest is taken.
          Entry* base = stack + sp;
          unsigned n = 0;
          hits |= 1u << c;
          do {
            c = simd::first_bit(hits);
            hits &= hits - 1;
            const Entry e{q.child[c], q.packs[c], tn[c]};
            unsigned j = n++;
            while (j > 0 && base[j - 1].t_near < e.t_near) {
              base[j] = base[j - 1];
              --j;
            }
            base[j] = e;
          } while (hits);
          cur = base[n - 1];
          sp += n - 1;
        }
        continue;
      }
    }
    // Pop the next entry still in front of the nearest hit.
    do {
      if (sp == 0) return found;
      cur = stack[--sp];
    } while (cur.t_near > t_cull);
  }
}

MemoryStats Bvh8::memory() const {
  return {nodes_.size() * sizeof(Bvh8Node), tris_.ref_bytes(), tris_.triangle_bytes()};
}

std::string Bvh8::describe() const {
  char buf[256];
  std::snprintf(buf, sizeof buf,
                "bvh8 (8-wide BVH, largest child adopted first): %zu-byte nodes, %zu nodes, %zu leaves in child slots, "
                "depth %u, %zu triangle packs of %d",
                sizeof(Bvh8Node), nodes_.size(), leaves_, depth_, tris_.pack_count(), kPackWidth);
  return buf;
}

}  // namespace atracer
