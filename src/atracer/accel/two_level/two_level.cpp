#include "atracer/accel/two_level/two_level.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <new>
#include <utility>

#include "atracer/accel/common/box_traversal.h"
#include "atracer/accel/common/slot_nodes.h"
#include "atracer/accel/common/traversal.h"
#include "atracer/util/error.h"

namespace atracer {

namespace {

bool identity(const Affine& a) {
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c)
      if (a.m[r][c] != (r == c ? 1.0f : 0.0f)) return false;
  return true;
}

/// Whether the ray may enter `b` within (tmin, t_cull]: a slab test with
/// slack (a ray it cannot decide, through a slab's plane with a zero
/// direction component, may), so that only rays that clearly miss are cut.
bool may_enter(const Ray& r, const BBox& b, float t_cull) {
  float t0 = r.tmin, t1 = t_cull;
  for (int a = 0; a < 3; ++a) {
    const float inv = 1.0f / r.dir[a];
    float tn = (b.lo[a] - r.org[a]) * inv, tf = (b.hi[a] - r.org[a]) * inv;
    if (!(tn <= tf)) std::swap(tn, tf);
    if (!(tn <= tf)) continue;  // NaN: undecided
    t0 = std::max(t0, tn);
    t1 = std::min(t1, tf);
  }
  return t0 <= t1 * (1 + 0x1p-16f) + 0x1p-100f;
}

}  // namespace

BBox world_box(const BBox& object, const Affine& to_world) {
  BBox b = to_world.box(object);
  if (b.empty()) return b;
  const Vec3 e = b.extent();
  float big = 0;
  for (int a = 0; a < 3; ++a) big = std::max({big, std::fabs(b.lo[a]), std::fabs(b.hi[a])});
  const float pad = std::max({e.x, e.y, e.z}) * 0x1p-16f + big * 0x1p-20f;
  b.lo = b.lo - Vec3{pad, pad, pad};
  b.hi = b.hi + Vec3{pad, pad, pad};
  return b;
}

std::vector<Triangle> flatten(std::span<const SceneView> meshes, std::span<const InstanceView> instances) {
  std::vector<Triangle> out;
  for (const InstanceView& inst : instances) {
    if (inst.mesh >= meshes.size()) throw Error("flatten: instance of mesh " + std::to_string(inst.mesh) + " of " + std::to_string(meshes.size()));
    const SceneView& m = meshes[inst.mesh];
    for (std::size_t t = 0; t < m.triangle_count(); ++t) {
      const Triangle tri = m.triangle(t);
      out.push_back({inst.to_world.point(tri.p0), inst.to_world.point(tri.p1), inst.to_world.point(tri.p2)});
    }
  }
  return out;
}

TwoLevel::TwoLevel(std::string bottom) : bottom_(std::move(bottom)) {
  if (bottom_.rfind("embree", 0) == 0)
    throw Error("two-level scenes: " + bottom_ + " has instancing of its own and cannot be a bottom level");
  (void)make_accel(bottom_);  // throws Error for an unknown name
}
TwoLevel::TwoLevel(TwoLevel&&) noexcept = default;
TwoLevel& TwoLevel::operator=(TwoLevel&&) noexcept = default;
TwoLevel::~TwoLevel() = default;

void TwoLevel::set_mesh_count(std::size_t meshes) {
  const std::size_t had = meshes_.size();
  meshes_.resize(meshes);
  for (std::size_t m = had; m < meshes; ++m) meshes_[m].accel = make_accel(bottom_);
}

const Accel& TwoLevel::mesh(std::size_t m) const {
  if (m >= meshes_.size()) throw Error("two-level scene: mesh " + std::to_string(m) + " of " + std::to_string(meshes_.size()));
  return *meshes_[m].accel;
}

bool TwoLevel::mesh_built(std::size_t m) const { return m < meshes_.size() && meshes_[m].built; }

void TwoLevel::build_mesh(std::size_t m, const SceneView& view, const BuildConfig& config) {
  (void)mesh(m);
  Mesh& mesh = meshes_[m];
  mesh.built = false;
  build_structure(*mesh.accel, view, config);
  mesh.box = view.bounds();
  mesh.built = true;
}

void TwoLevel::refit_mesh(std::size_t m, const SceneView& view) {
  if (!mesh_built(m)) throw Error("two-level scene: mesh " + std::to_string(m) + " is refitted before it is built");
  Mesh& mesh = meshes_[m];
  mesh.accel->refit(view);
  mesh.box = view.bounds();
}

void TwoLevel::build_top(std::span<const InstanceView> instances, const BuildConfig& config) {
  config.validate();
  std::vector<Placed> placed(instances.size());
  std::vector<PrimRef> refs;
  std::vector<std::uint32_t> ref_instance;
  // Checked into locals first: an instance refused leaves the last top level whole.
  std::vector<BBox> boxes(instances.size());
  std::vector<Direct> direct;
  for (std::size_t i = 0; i < instances.size(); ++i) {
    const InstanceView& inst = instances[i];
    auto refuse = [&](const std::string& what) { throw Error("two-level scene: instance " + std::to_string(i) + " " + what); };
    if (!mesh_built(inst.mesh)) refuse("names mesh " + std::to_string(inst.mesh) + ", which is not built");
    if (!inst.to_world.finite()) refuse("has a transform that is not finite");
    if (!inst.to_world.inverse(placed[i].to_object)) refuse("has a transform that cannot be inverted");
    placed[i].mesh = inst.mesh;
    boxes[i] = world_box(meshes_[inst.mesh].box, inst.to_world);
    if (boxes[i].empty()) continue;  // an empty mesh: nothing to hit
    if (identity(inst.to_world)) {
      direct.push_back({inst.mesh, static_cast<std::uint32_t>(i)});
      continue;
    }
    refs.push_back({boxes[i], boxes[i].center()});
    ref_instance.push_back(static_cast<std::uint32_t>(i));
  }
  boxes_ = std::move(boxes);
  direct_ = std::move(direct);
  watertight_ = config.watertight;
  nodes_.clear();
  instances_.clear();
  ids_.clear();
  box_ = BBox{};
  sah_cost_ = 0;
  if (!refs.empty()) {
    BuildConfig top;
    top.threads = config.threads;
    top.max_leaf = kMaxLeafInstances;
    build_binned_sah(refs, top, tree_, &scratch_);
    collapse_wide(tree_, wide_);
    for (const std::uint32_t k : tree_.prim_ids) {
      instances_.push_back(placed[ref_instance[k]]);
      ids_.push_back(ref_instance[k]);
    }
    nodes_.resize(wide_.nodes.size());
    for (std::size_t k = 0; k < wide_.nodes.size(); ++k) {
      const auto& w = wide_.nodes[k];
      Bvh8Node q{};
      for (int c = 0; c < Bvh8Node::kWidth; ++c) {
        if (c >= w.count) {
          q.child[c] = Bvh8Node::kEmptySlot;
          set_slot_box(q, c, BBox{});
          continue;
        }
        const BvhNode& n = tree_.nodes[w.child[c].bin];
        set_slot_box(q, c, n.bounds);
        if (n.is_leaf()) {
          q.child[c] = Bvh8Node::kLeafBit | n.first;
          q.packs[c] = static_cast<std::uint16_t>(n.count);
        } else {
          q.child[c] = w.child[c].wide;
        }
      }
      nodes_[k] = q;
    }
    box_ = node_box(nodes_[0]);
    sah_cost_ = atracer::sah_cost(tree_, top);
  }
  // The top tree's cost (scaled to the box of everything) plus every
  // instance's mesh cost by its box's area.
  BBox all = box_;
  for (const Direct& d : direct_) all.extend(boxes_[d.id]);
  const float root = all.half_area();
  if (root <= 0) return;
  if (!nodes_.empty()) sah_cost_ *= static_cast<double>(box_.half_area() / root);
  for (std::size_t i = 0; i < instances.size(); ++i)
    if (!boxes_[i].empty()) sah_cost_ += static_cast<double>(boxes_[i].half_area() / root) * meshes_[instances[i].mesh].accel->sah_cost();
}

template <bool AnyHit, bool Watertight, class Leaf>
bool TwoLevel::walk_top(const Ray& ray, const float& t_cull, const bool& found, Leaf&& leaf, TraversalStats* stats) const {
  constexpr int kW = Bvh8Node::kWidth;
  constexpr unsigned kStackSize = (kW - 1) * kBinaryStackSize + 1;
  const SlabRay<kW, false> slab(box_ray<Watertight>(ray, box_), ray);
  using Entry = SlotStackEntry<AnyHit>;
  return traverse_boxes<AnyHit, kStackSize>(
      slot_entry<AnyHit>(0, 0, ray.tmin), t_cull, found, [](const Entry& e) { return (e.ref & Bvh8Node::kLeafBit) != 0; },
      [&](const Entry& e) { return leaf(e.ref & ~Bvh8Node::kLeafBit, e); },
      [&](Entry& e, Entry* stk, unsigned& sp) {
        const Bvh8Node& q = nodes_[e.ref];
        simd::vfloat<kW> tn;
        const unsigned hits = slab.test(q, t_cull, tn);
        if (!hits) return false;
        auto make = [&](int c) { return slot_entry<AnyHit>(q.child[c], q.packs[c], tn[c]); };
        if constexpr (AnyHit) e = slot_order(hits, make, stk, sp);
        else e = nearest_first(hits, make, stk, sp);
        return true;
      },
      stats);
}

template <bool AnyHit, bool Watertight>
bool TwoLevel::traverse(std::conditional_t<AnyHit, const Ray, Ray>& ray, InstanceHit* hit, TraversalStats* stats) const {
  float t_cull = ray.tmax * kCullPad;
  bool found = false;
  for (const Direct& d : direct_) {  // the still meshes, with the world ray
    const Accel& mesh = *meshes_[d.mesh].accel;
    if constexpr (AnyHit) {
      if (mesh.occluded(ray, stats)) return true;
    } else {
      Hit h;
      if (mesh.intersect(ray, h, stats)) {  // shortens ray.tmax
        t_cull = h.t * kCullPad;
        hit->hit = h;
        hit->instance = d.id;
        found = true;
      }
    }
  }
  if (nodes_.empty()) return found;
  return walk_top<AnyHit, Watertight>(
      ray, t_cull, found,
      [&](std::uint32_t first, const SlotStackEntry<AnyHit>& e) {
        for (std::uint32_t k = first; k < first + e.packs; ++k) {
          const Placed& p = instances_[k];
          Ray local = to_object(p, ray);
          const Accel& mesh = *meshes_[p.mesh].accel;
          if constexpr (AnyHit) {
            if (mesh.occluded(local, stats)) return true;
          } else {
            Hit h;
            if (mesh.intersect(local, h, stats)) {
              ray.tmax = h.t;
              t_cull = h.t * kCullPad;
              hit->hit = h;
              hit->instance = ids_[k];
              found = true;
            }
          }
        }
        return false;
      },
      stats);
}

template <bool Watertight>
void TwoLevel::collect(const Ray* rays, std::size_t n, std::uint32_t active, Gather& g, TraversalStats* stats) const {
  // Closest hit's boxes (entries carry their distance), never culled by a hit.
  constexpr int kW = Bvh8Node::kWidth;
  constexpr unsigned kStackSize = (kW - 1) * kBinaryStackSize + 1;
  using Slab = SlabRay<kW, false>;
  alignas(Slab) unsigned char storage[kBatch * sizeof(Slab)];
  const Slab* slab[kBatch];
  float t_cull[kBatch];
  for (std::size_t j = 0; j < n; ++j) {
    slab[j] = new (storage + j * sizeof(Slab)) Slab(box_ray<Watertight>(rays[j], box_), rays[j]);  // trivially destructible
    t_cull[j] = rays[j].tmax * kCullPad;
  }
  struct Item {
    std::uint32_t node, rays;
  };
  Item stack[kStackSize];
  unsigned sp = 0;
  stack[sp++] = {0, active & (n >= 32 ? ~0u : (1u << n) - 1)};
  if (stack[0].rays == 0) return;
  while (sp) {
    const Item item = stack[--sp];
    const Bvh8Node& q = nodes_[item.node];
    std::uint32_t below[kW] = {};
    for (std::uint32_t bits = item.rays; bits; bits &= bits - 1) {
      const auto j = static_cast<std::uint32_t>(std::countr_zero(bits));
      ATRACER_COUNT(stats, nodes_visited, 1);
      simd::vfloat<kW> tn;
      for (unsigned hits = slab[j]->test(q, t_cull[j], tn); hits; hits &= hits - 1) {
        const int c = std::countr_zero(hits);
        if (!(q.child[c] & Bvh8Node::kLeafBit)) {
          below[c] |= 1u << j;
          continue;
        }
        const std::uint32_t first = q.child[c] & ~Bvh8Node::kLeafBit;
        for (std::uint32_t k = first; k < first + q.packs[c]; ++k) {
          if (g.rays[k] == 0) {
            g.touched.push_back(k);
            g.nearest[k] = tn[c];
          }
          g.rays[k] |= 1u << j;
          g.nearest[k] = std::min(g.nearest[k], tn[c]);
          g.entry[k * kBatch + j] = tn[c];
        }
      }
    }
    for (int c = 0; c < kW; ++c)
      if (below[c]) stack[sp++] = {q.child[c], below[c]};
  }
}

void TwoLevel::gather(const Ray* rays, std::size_t n, std::uint32_t active, Gather& g, TraversalStats* stats) const {
  for (const std::uint32_t k : g.touched)  // what a call that threw left (each call clears its own)
    if (k < g.rays.size()) g.rays[k] = 0;
  g.touched.clear();
  if (nodes_.empty()) return;
  if (g.rays.size() != instances_.size()) {
    g.rays.assign(instances_.size(), 0);
    g.nearest.assign(instances_.size(), 0.0f);
    g.entry.assign(instances_.size() * kBatch, 0.0f);
  }
  // Rays that miss the whole top level's box before their nearest hit so far
  // (a still mesh's, say) skip its walk.
  for (std::uint32_t bits = active & (n >= 32 ? ~0u : (1u << n) - 1); bits; bits &= bits - 1) {
    const int j = std::countr_zero(bits);
    if (!may_enter(rays[j], box_, rays[j].tmax * kCullPad)) active &= ~(1u << j);
  }
  if (watertight_) collect<true>(rays, n, active, g, stats);
  else collect<false>(rays, n, active, g, stats);
  // The instances nearest first (ties: the lower slot), so that later ones meet shorter rays.
  std::sort(g.touched.begin(), g.touched.end(),
            [&](std::uint32_t a, std::uint32_t b) { return g.nearest[a] != g.nearest[b] ? g.nearest[a] < g.nearest[b] : a < b; });
}

template <class Skip>
std::size_t TwoLevel::take_rays(Gather& g, std::uint32_t slot, const Ray* rays, Ray* local, std::uint32_t* index, Skip&& skip) const {
  const Placed& p = instances_[slot];
  std::size_t m = 0;
  for (std::uint32_t bits = g.rays[slot]; bits; bits &= bits - 1) {
    const auto j = static_cast<std::uint32_t>(std::countr_zero(bits));
    if (skip(j)) continue;
    local[m] = to_object(p, rays[j]);
    index[m++] = j;
  }
  g.rays[slot] = 0;
  return m;
}

void TwoLevel::intersect_batch(std::span<Ray> rays, std::span<InstanceHit> hits, TraversalStats* stats) const {
  if (instances_.size() > kBatchInstances) {
    for (std::size_t i = 0; i < rays.size(); ++i) intersect(rays[i], hits[i], stats);
    return;
  }
  thread_local Gather g;
  for (std::size_t base = 0; base < rays.size(); base += kBatch) {
    const std::size_t n = std::min(kBatch, rays.size() - base);
    Ray* r = rays.data() + base;
    InstanceHit* h = hits.data() + base;
    Ray local[kBatch];
    Hit local_hits[kBatch];
    std::uint32_t index[kBatch];
    for (const Direct& d : direct_) {  // the still meshes first, with the world rays (a hit shortens its ray)
      std::fill(local_hits, local_hits + n, Hit{});
      meshes_[d.mesh].accel->intersect_batch(std::span<Ray>(r, n), std::span<Hit>(local_hits, n), stats);
      for (std::size_t j = 0; j < n; ++j)
        if (local_hits[j].valid()) h[j] = {local_hits[j], d.id};
    }
    gather(r, n, ~0u, g, stats);
    for (const std::uint32_t slot : g.touched) {
      const Placed& p = instances_[slot];
      // Not a ray the slot's box meets behind its nearest hit so far.
      const std::size_t m = take_rays(g, slot, r, local, index, [&](std::uint32_t j) { return g.entry[slot * kBatch + j] > r[j].tmax * kCullPad; });
      if (m == 0) continue;
      std::fill(local_hits, local_hits + m, Hit{});
      meshes_[p.mesh].accel->intersect_batch(std::span<Ray>(local, m), std::span<Hit>(local_hits, m), stats);
      for (std::size_t i = 0; i < m; ++i) {
        Ray& w = r[index[i]];
        if (local_hits[i].valid() && local_hits[i].t < w.tmax) {
          w.tmax = local_hits[i].t;
          h[index[i]] = {local_hits[i], ids_[slot]};
        }
      }
    }
  }
}

void TwoLevel::occluded_batch(std::span<const Ray> rays, std::span<std::uint8_t> occluded, TraversalStats* stats) const {
  if (instances_.size() > kBatchInstances) {
    for (std::size_t i = 0; i < rays.size(); ++i) occluded[i] = this->occluded(rays[i], stats) ? 1 : 0;
    return;
  }
  thread_local Gather g;
  for (std::size_t base = 0; base < rays.size(); base += kBatch) {
    const std::size_t n = std::min(kBatch, rays.size() - base);
    const Ray* r = rays.data() + base;
    std::uint8_t* o = occluded.data() + base;
    std::fill(o, o + n, std::uint8_t{0});
    Ray local[kBatch];
    std::uint8_t local_occ[kBatch];
    std::uint32_t index[kBatch];
    std::uint32_t open = ~0u;  // the rays not yet blocked
    for (const Direct& d : direct_) {
      meshes_[d.mesh].accel->occluded_batch(std::span<const Ray>(r, n), std::span<std::uint8_t>(local_occ, n), stats);
      for (std::size_t j = 0; j < n; ++j)
        if (local_occ[j]) { o[j] = 1; open &= ~(1u << j); }
    }
    gather(r, n, open, g, stats);
    for (const std::uint32_t slot : g.touched) {
      const Placed& p = instances_[slot];
      const std::size_t m = take_rays(g, slot, r, local, index, [&](std::uint32_t j) { return o[j] != 0; });  // not a blocked ray
      if (m == 0) continue;
      meshes_[p.mesh].accel->occluded_batch(std::span<const Ray>(local, m), std::span<std::uint8_t>(local_occ, m), stats);
      for (std::size_t i = 0; i < m; ++i)
        if (local_occ[i]) o[index[i]] = 1;
    }
  }
}

bool TwoLevel::intersect(Ray& ray, InstanceHit& hit, TraversalStats* stats) const {
  return watertight_ ? traverse<false, true>(ray, &hit, stats) : traverse<false, false>(ray, &hit, stats);
}

bool TwoLevel::occluded(const Ray& ray, TraversalStats* stats) const {
  return watertight_ ? traverse<true, true>(ray, nullptr, stats) : traverse<true, false>(ray, nullptr, stats);
}

MemoryStats TwoLevel::memory() const {
  MemoryStats m{nodes_.size() * sizeof(Bvh8Node), instances_.size() * (sizeof(Placed) + sizeof(std::uint32_t)) + direct_.size() * sizeof(Direct), 0};
  for (const Mesh& mesh : meshes_) {
    const MemoryStats b = mesh.accel->memory();
    m.node_bytes += b.node_bytes;
    m.ref_bytes += b.ref_bytes;
    m.triangle_bytes += b.triangle_bytes;
  }
  return m;
}

}  // namespace atracer
