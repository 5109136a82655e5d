#include "atracer/accel/bvh8/bvh8_mb.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include "atracer/accel/common/box_traversal.h"
#include "atracer/accel/common/motion_leaves.h"
#include "atracer/util/error.h"

namespace atracer {
namespace {
constexpr int kW = Bvh8Node::kWidth;
constexpr int kPack = Bvh8::kPackWidth;
constexpr unsigned kStack = (kW - 1) * kBinaryStackSize + 1;
}  // namespace

void Bvh8Mb::build_motion(const SceneView& open, const SceneView& close, const BuildConfig& config) {
  check_motion_views(open, close);
  take_config(config);
  // Corners in the packs (the watertight layout) whichever test is asked for:
  // the corners are what is lerped (MotionLeaves).
  BuildConfig corners = config;
  corners.watertight = true;
  ready_ = false;  // until both ends are whole: a failure half-way leaves nothing to trace
  open_.build(open, corners);
  close_.copy_tree(open_);
  close_.refit(close);
  triangles_ = open.triangle_count();
  finish_refit();
  ready_ = true;
}

void Bvh8Mb::refit_motion(const SceneView& open, const SceneView& close) {
  check_motion_views(open, close);
  ATRACER_CHECK(open.triangle_count() == triangles_, "refit needs the topology of the last build");
  ready_ = false;
  open_.refit(open);
  close_.refit(close);
  finish_refit();
  ready_ = true;
}

void Bvh8Mb::finish_refit() {
  box_ = open_.bounds();
  box_.extend(close_.bounds());
  // The lerps' roundings: the boxes' (open (1 - t) + close t) and the
  // corners' (lerp_point) each err by up to about 2 ulps of the largest
  // coordinate, wherever the ray starts; 16 half-ulps of it, on top of the
  // watertight widening (which is measured from the ray's origin).
  float largest = 0.0f;
  for (int a = 0; a < 3; ++a) largest = std::max({largest, std::fabs(box_.lo[a]), std::fabs(box_.hi[a])});
  lerp_pad_ = box_.empty() ? 0.0f : kLerpPadHalfUlps * 0.5f * std::numeric_limits<float>::epsilon() * largest;
  // The SAH cost of the tree halfway through the shutter is not known; the
  // two ends' mean stands for it (-fpb auto reads it).
  sah_cost_ = 0.5 * (open_.sah_cost() + close_.sah_cost());
}

template <bool AnyHit, bool Watertight>
bool Bvh8Mb::traverse(TraceRay<AnyHit>& ray, float time, Hit* hit, TraversalStats* stats) const {
  using F = simd::vfloat<kW>;
  ATRACER_COUNT(stats, rays, 1);
  const auto& n0 = open_.nodes();
  const auto& n1 = close_.nodes();
  if (n0.empty() || !ready_) return false;
  // The box test is always widened: the lerped boxes and the lerped corners
  // round apart by a few ulps of the coordinates (lerp_pad_), and the
  // watertight test's own slack besides.
  RayPrecomp rp(ray);
  rp.widen(watertight_box_pad(box_, ray.org) + lerp_pad_);
  const SlabRay<kW, !AnyHit> slab(rp, ray);
  const LanesFor<kPack, Watertight> lanes(ray);
  const MotionLeaves<kPack> tris(open_.triangles(), close_.triangles(), time, Watertight);
  const F t = F::broadcast(time), keep = F::broadcast(1.0f - time);
  float t_cull = ray.tmax * kCullPad;
  bool found = false;
  using Entry = SlotStackEntry<AnyHit>;
  return traverse_boxes<AnyHit, kStack>(
      slot_entry<AnyHit>(0, 0, ray.tmin), t_cull, found,
      [](const Entry& e) ATRACER_INLINE_LAMBDA { return (e.ref & Bvh8Node::kLeafBit) != 0; },
      [&](const Entry& e) ATRACER_INLINE_LAMBDA {
        return test_leaf<AnyHit>(tris, e.ref & ~Bvh8Node::kLeafBit, e.packs, lanes, ray, hit, found, t_cull, stats);
      },
      [&](Entry& e, Entry* stk, unsigned& sp) ATRACER_INLINE_LAMBDA {
        const Bvh8Node& q = n0[e.ref];
        const Bvh8Node& r = n1[e.ref];
        simd::vfloat<kW> tn;
        // The boxes as open (1 - t) + close t, not lerp_point's form, which
        // makes an empty slot (+-inf at both ends) NaN at every time (inf -
        // inf); this form is NaN only at times 0 and 1 (inf x 0), where the
        // slot's NaN slab distances let the ray in, to no packs (kEmptySlot,
        // packs 0). The two forms round apart by an ulp or two, which the
        // widened box test covers.
        const unsigned hits = slab.test_rows(
            [&](int row) ATRACER_INLINE_LAMBDA { return F::load(q.bounds[row]) * keep + F::load(r.bounds[row]) * t; },
            t_cull, tn);
        if (!hits) return false;
        auto make = [&](int c) ATRACER_INLINE_LAMBDA { return slot_entry<AnyHit>(q.child[c], q.packs[c], tn[c]); };
        if constexpr (AnyHit) e = slot_order(hits, make, stk, sp);
        else e = nearest_first(hits, make, stk, sp);
        return true;
      },
      stats);
}

bool Bvh8Mb::intersect_at(Ray& ray, float time, Hit& hit, TraversalStats* stats) const {
  return watertight_ ? traverse<false, true>(ray, time, &hit, stats) : traverse<false, false>(ray, time, &hit, stats);
}

bool Bvh8Mb::occluded_at(const Ray& ray, float time, TraversalStats* stats) const {
  return watertight_ ? traverse<true, true>(ray, time, nullptr, stats) : traverse<true, false>(ray, time, nullptr, stats);
}

MemoryStats Bvh8Mb::memory() const {
  const MemoryStats a = open_.memory(), b = close_.memory();
  return {a.node_bytes + b.node_bytes, a.ref_bytes, a.triangle_bytes + b.triangle_bytes};
}

std::string Bvh8Mb::describe() const {
  char buf[160];
  std::snprintf(buf, sizeof buf, "bvh8 with motion blur: one tree, its boxes and corners at the shutter's open and close; ");
  return buf + open_.describe();
}

}  // namespace atracer
