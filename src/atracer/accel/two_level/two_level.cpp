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

bool same(const Affine& a, const Affine& b) {
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c)
      if (a.m[r][c] != b.m[r][c]) return false;
  return true;
}

/// A world box grown by 2^-16 of its size plus 2^-20 of its largest coordinate.
BBox padded(BBox b) {
  if (b.empty()) return b;
  const Vec3 e = b.extent();
  float big = 0;
  for (int a = 0; a < 3; ++a) big = std::max({big, std::fabs(b.lo[a]), std::fabs(b.hi[a])});
  const float pad = std::max({e.x, e.y, e.z}) * 0x1p-16f + big * 0x1p-20f;
  b.lo = b.lo - Vec3{pad, pad, pad};
  b.hi = b.hi + Vec3{pad, pad, pad};
  return b;
}
}  // namespace

BBox world_box(const BBox& object, const Affine& to_world) { return padded(to_world.box(object)); }

BBox world_box(const BBox& object, const AffineMotion& motion) { return padded(motion.sweep(object)); }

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
  if (mesh.motion) {  // built for two ends before: a structure of one again
    mesh.accel = make_accel(bottom_);
    mesh.motion = nullptr;
  }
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

void TwoLevel::build_mesh_motion(std::size_t m, const SceneView& open, const SceneView& close, const BuildConfig& config) {
  (void)mesh(m);
  Mesh& mesh = meshes_[m];
  mesh.built = false;
  if (!mesh.motion) {
    auto made = make_motion_accel(bottom_);  // Error for a bottom without motion blur
    mesh.motion = made.get();
    mesh.accel = std::move(made);
  }
  config.validate();
  mesh.motion->build_motion(open, close, config);
  mesh.box = merge(open.bounds(), close.bounds());
  mesh.built = true;
}

void TwoLevel::refit_mesh_motion(std::size_t m, const SceneView& open, const SceneView& close) {
  if (!mesh_built(m) || !meshes_[m].motion) throw Error("two-level scene: mesh " + std::to_string(m) + " is refitted for a shutter before it is built for one");
  Mesh& mesh = meshes_[m];
  mesh.motion->refit_motion(open, close);
  mesh.box = merge(open.bounds(), close.bounds());
}

bool TwoLevel::moves() const {
  if (!moving_.empty()) return true;
  for (const Mesh& m : meshes_)
    if (m.motion) return true;
  return false;
}

bool TwoLevel::to_object_at(const Placed& p, const Ray& r, float time, Ray& out) const {
  if (p.moving == kStill || time <= 0) {
    out = to_object(p, r);
    return true;
  }
  const Moving& mv = moving_[p.moving];
  Affine inv;
  if (time >= 1) inv = mv.close_to_object;
  else if (!mv.motion.at(time).inverse(inv)) return false;
  out = {inv.point(r.org), r.tmin, inv.vector(r.dir), r.tmax};
  return true;
}

void TwoLevel::build_top(std::span<const InstanceView> instances, const BuildConfig& config, std::span<const InstanceView> close) {
  config.validate();
  if (!close.empty() && close.size() != instances.size())
    throw Error("two-level scene: " + std::to_string(close.size()) + " instances at the shutter's close, " + std::to_string(instances.size()) +
                " at its open");
  std::vector<Placed> placed(instances.size());
  std::vector<Moving> moving;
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
    if (!close.empty() && close[i].mesh != inst.mesh)
      refuse("has mesh " + std::to_string(close[i].mesh) + " at the shutter's close, " + std::to_string(inst.mesh) + " at its open");
    const bool moves = !close.empty() && !same(inst.to_world, close[i].to_world);
    if (moves) {
      const Affine& end = close[i].to_world;
      Affine close_inverse;
      if (!end.finite()) refuse("has a transform at the shutter's close that is not finite");
      if (!end.inverse(close_inverse)) refuse("has a transform at the shutter's close that cannot be inverted");
      Moving mv{{}, close_inverse};
      try {
        mv.motion = AffineMotion(inst.to_world, end, mesh_pivot(inst.mesh));
      } catch (const Error& e) {
        refuse(std::string("over the shutter: ") + e.what());
      }
      boxes[i] = world_box(meshes_[inst.mesh].box, mv.motion);
      placed[i].moving = static_cast<std::uint32_t>(moving.size());
      moving.push_back(mv);
    } else {
      boxes[i] = world_box(meshes_[inst.mesh].box, inst.to_world);
    }
    if (boxes[i].empty()) continue;  // an empty mesh: nothing to hit
    if (!moves && identity(inst.to_world)) {
      direct.push_back({inst.mesh, static_cast<std::uint32_t>(i)});
      continue;
    }
    refs.push_back({boxes[i], boxes[i].center()});
    ref_instance.push_back(static_cast<std::uint32_t>(i));
  }
  boxes_ = std::move(boxes);
  direct_ = std::move(direct);
  moving_ = std::move(moving);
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
bool TwoLevel::traverse(std::conditional_t<AnyHit, const Ray, Ray>& ray, float time, InstanceHit* hit, TraversalStats* stats) const {
  float t_cull = ray.tmax * kCullPad;
  bool found = false;
  for (const Direct& d : direct_) {  // the still meshes, with the world ray
    const Mesh& mesh = meshes_[d.mesh];
    if constexpr (AnyHit) {
      if (mesh_occluded(mesh, ray, time, stats)) return true;
    } else {
      Hit h;
      if (mesh_intersect(mesh, ray, time, h, stats)) {  // shortens ray.tmax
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
          Ray local;
          if (!to_object_at(p, ray, time, local)) continue;
          const Mesh& mesh = meshes_[p.mesh];
          if constexpr (AnyHit) {
            if (mesh_occluded(mesh, local, time, stats)) return true;
          } else {
            Hit h;
            if (mesh_intersect(mesh, local, time, h, stats)) {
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

bool TwoLevel::intersect(Ray& ray, InstanceHit& hit, TraversalStats* stats) const { return intersect_at(ray, 0.0f, hit, stats); }

bool TwoLevel::occluded(const Ray& ray, TraversalStats* stats) const { return occluded_at(ray, 0.0f, stats); }

bool TwoLevel::intersect_at(Ray& ray, float time, InstanceHit& hit, TraversalStats* stats) const {
  return watertight_ ? traverse<false, true>(ray, time, &hit, stats) : traverse<false, false>(ray, time, &hit, stats);
}

bool TwoLevel::occluded_at(const Ray& ray, float time, TraversalStats* stats) const {
  return watertight_ ? traverse<true, true>(ray, time, nullptr, stats) : traverse<true, false>(ray, time, nullptr, stats);
}

MemoryStats TwoLevel::memory() const {
  MemoryStats m{nodes_.size() * sizeof(Bvh8Node),
                instances_.size() * (sizeof(Placed) + sizeof(std::uint32_t)) + direct_.size() * sizeof(Direct) + moving_.size() * sizeof(Moving), 0};
  for (const Mesh& mesh : meshes_) {
    const MemoryStats b = mesh.accel->memory();
    m.node_bytes += b.node_bytes;
    m.ref_bytes += b.ref_bytes;
    m.triangle_bytes += b.triangle_bytes;
  }
  return m;
}

}  // namespace atracer
