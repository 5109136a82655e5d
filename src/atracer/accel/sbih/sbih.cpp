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
  tris_.clear(config.watertight);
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

void Sbih::refit(const SceneView& scene) {
  // An empty scene builds no nodes; its refit, like bvh's and brute's, has nothing to do.
  if (nodes_.empty()) {
    ATRACER_CHECK(scene.triangle_count() == 0, "refit needs the topology of the last build (refit before build?)");
    return;
  }
  tris_.refit(scene, threads_);
  sweep();
}

void Sbih::sweep() {
  // Post-order with an explicit stack bounded by the depth: no allocation.
  SahSum sah{cost_traversal_, cost_intersect_};
  struct Frame { std::uint32_t node; int next; BBox acc; };
  Frame stack[kFourWayMaxDepth + 2];
  unsigned sp = 0;
  stack[sp++] = {0, 0, BBox{}};
  BBox ret;
  bool returning = false;
  while (sp > 0) {
    Frame& f = stack[sp - 1];
    SbihNode& node = nodes_[f.node];
    if (node.is_leaf()) {
      ret = tris_.leaf_bounds(node.ref, node.packs());
      sah.leaf(ret, node.packs() * kPackWidth);
      returning = true;
      --sp;
      continue;
    }
    if (returning) {
      const int c = f.next - 1;  // the child that just returned
      const std::uint32_t a = node.axis();
      if (c >= 1) node.min[c - 1] = ret.lo[a];
      if (c <= 2) node.max[c] = ret.hi[a];
      f.acc.extend(ret);
      returning = false;
    }
    if (f.next < 4) {
      const std::uint32_t child = node.ref + static_cast<std::uint32_t>(f.next++);
      stack[sp++] = {child, 0, BBox{}};
    } else {
      ret = f.acc;
      sah.inner(ret);
      returning = true;
      --sp;
    }
  }
  box_ = ret;
  sah_cost_ = sah.cost(box_);
}

void Sbih::save(BlobWriter& out) const {
  out.array(nodes_);
  tris_.save(out);
  out.pod(box_);
  out.pod<std::uint64_t>(leaves_);
}

void Sbih::load(BlobReader& in, const BuildConfig& config, const SceneView& view) {
  const auto triangles = static_cast<std::uint32_t>(view.triangle_count());
  take_config(config);
  in.array(nodes_, "the SBIH nodes");
  tris_.load(in, view, config.watertight);
  box_ = in.pod<BBox>("the scene box");
  leaves_ = in.pod<std::uint64_t>("the leaf count");
  if (triangles && nodes_.empty()) throw in.corrupt("a SBIH over triangles has no nodes");
  depth_ = check_tree(in, nodes_.size(), kFourWayMaxDepth, [&](std::uint32_t k, auto&& child) {
    const SbihNode& node = nodes_[k];
    if (node.is_leaf()) {
      check_pack_range(in, node.ref, node.packs(), tris_.pack_count());
    } else {
      if (node.data > 2) throw in.corrupt("an SBIH node has flags " + std::to_string(node.data));
      for (std::uint64_t c = 0; c < 4; ++c) child(node.ref + c);
    }
  });
}

template <bool AnyHit, bool Watertight>
bool Sbih::traverse(Ray& ray, Hit* hit, TraversalStats* stats) const {
  using F = simd::vfloat<4>;
  ATRACER_COUNT(stats, rays, 1);
  if (nodes_.empty()) return false;
  const RayPrecomp rp = box_ray<Watertight>(ray, box_);
  const LanesFor<kPackWidth, Watertight> lanes(ray);
  float t_cull = ray.tmax * kCullPad;
  float tn = ray.tmin, tf = t_cull;
  // The root's implied box is the scene box; every child interval clips further.
  if (!clip_to_box(box_, rp, tn, tf)) return false;

  struct Entry { std::uint32_t node; float tn, tf; };
  Entry stack[kStackSize];
  unsigned sp = 0;
  stack[sp++] = {0, tn, tf};
  bool found = false;
  while (sp > 0) {
    const Entry e = stack[--sp];
    tn = e.tn;
    tf = std::min(e.tf, t_cull);
    if (tn > tf) continue;
    ATRACER_COUNT(stats, nodes_visited, 1);
    const SbihNode& node = nodes_[e.node];
    if (node.is_leaf()) {
      if (test_leaf<AnyHit>(tris_, node.ref, node.packs(), lanes, ray, hit, found, t_cull, stats)) return true;
      continue;
    }
    const std::uint32_t a = node.axis();
    F lo, hi;
    lo.set(0, -kInfinity); lo.set(1, node.min[0]); lo.set(2, node.min[1]); lo.set(3, node.min[2]);
    hi.set(0, node.max[0]); hi.set(1, node.max[1]); hi.set(2, node.max[2]); hi.set(3, kInfinity);
    F ctn, ctf;
    const bool neg = rp.sign[a] != 0;
    const unsigned hits = clip_four<Watertight>(lo, hi, rp, static_cast<int>(a), tn, tf, ctn, ctf);
    // Front to back along the axis: push the far children first.
    for (int k = 0; k < 4; ++k) {
      const int c = neg ? k : 3 - k;
      if (hits & (1u << c)) stack[sp++] = {node.ref + static_cast<std::uint32_t>(c), ctn[c], ctf[c]};
    }
  }
  return found;
}

MemoryStats Sbih::memory() const { return {nodes_.size() * sizeof(SbihNode), tris_.ref_bytes(), tris_.triangle_bytes()}; }

std::string Sbih::describe() const {
  char buf[256];
  std::snprintf(buf, sizeof buf, "sbih (shallow 4-wide BIH): %zu-byte nodes, %zu nodes (%zu leaves), depth %u, %zu packs of %d",
                sizeof(SbihNode), nodes_.size(), leaves_, depth_, tris_.pack_count(), kPackWidth);
  return buf;
}

}  // namespace atracer
