#include "atracer/accel/bvh/spatial_sah.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

#include "atracer/accel/bvh/sah_bins.h"
#include "atracer/util/error.h"

namespace atracer {
namespace {

using sah::Box4;
using sah::f4;
using sah::Ref;

/// A node waiting to be built: its references (boxes of the parts of
/// their triangles inside the node) and its slot.
struct Task {
  std::uint32_t node, depth;
  std::vector<Ref> refs;
};

BBox box_of(const Ref& r) { return {{r.lo[0], r.lo[1], r.lo[2]}, {r.hi[0], r.hi[1], r.hi[2]}}; }

/// The best spatial split of a node on one axis: cut after bin `bin` of
/// kSpatialBins equal bins over [lo, lo + kSpatialBins * width).
struct SpatialSplit {
  int axis = -1;
  unsigned bin = 0;
  float cost = kInfinity;
  float plane = 0.0f;
};

SpatialSplit best_spatial(std::span<const Triangle> tris, const std::vector<Ref>& refs, const BBox& bounds, const BuildConfig& config,
                          unsigned pack) {
  SpatialSplit best;
  const float inv_area = 1.0f / std::max(bounds.half_area(), 1e-30f);
  for (int a = 0; a < 3; ++a) {
    const auto axis = static_cast<std::size_t>(a);
    const float lo = bounds.lo[axis], extent = bounds.hi[axis] - lo;
    if (!(extent > 0)) continue;
    const float width = extent / static_cast<float>(kSpatialBins), inv_width = 1.0f / width;
    std::array<BBox, kSpatialBins> box{};
    std::array<std::uint32_t, kSpatialBins> enter{}, exit{};
    auto bin_of = [&](float x) {
      const float b = std::floor((x - lo) * inv_width);
      return static_cast<unsigned>(std::clamp(b, 0.0f, static_cast<float>(kSpatialBins - 1)));
    };
    for (const Ref& r : refs) {
      const BBox rb = box_of(r);
      const unsigned b0 = bin_of(rb.lo[axis]), b1 = bin_of(rb.hi[axis]);
      ++enter[b0];
      ++exit[b1];
      if (b0 == b1) {
        box[b0].extend(rb);
        continue;
      }
      // Cut at each bin boundary in turn, the rest going on to the next bin (Embree's spatial binning).
      const Triangle& t = tris[r.id()];
      BBox rest = rb;
      for (unsigned b = b0; b < b1 && !rest.empty(); ++b) {
        BBox part, next;
        split_bounds(t, rest, a, lo + static_cast<float>(b + 1) * width, part, next);
        box[b].extend(part);
        rest = next;
      }
      box[b1].extend(rest);
    }
    // Sweep: right sides from the top, then each cut's cost.
    std::array<float, kSpatialBins> right_area{};
    std::array<std::uint32_t, kSpatialBins> right_count{};
    BBox acc;
    std::uint32_t cnt = 0;
    for (unsigned b = kSpatialBins - 1; b > 0; --b) {
      acc.extend(box[b]);
      cnt += exit[b];
      right_area[b] = acc.half_area();
      right_count[b] = cnt;
    }
    acc = BBox{};
    cnt = 0;
    for (unsigned b = 0; b + 1 < kSpatialBins; ++b) {
      acc.extend(box[b]);
      cnt += enter[b];
      if (cnt == 0 || right_count[b + 1] == 0) continue;
      const float cost = config.cost_traversal +
                         config.cost_intersect * inv_area *
                             (acc.half_area() * sah::sah_count(cnt, pack) + right_area[b + 1] * sah::sah_count(right_count[b + 1], pack));
      if (cost < best.cost) best = {a, b, cost, lo + static_cast<float>(b + 1) * width};
    }
  }
  return best;
}

}  // namespace

void split_bounds(const Triangle& t, const BBox& box, int axis, float pos, BBox& left, BBox& right) {
  const auto ax = static_cast<std::size_t>(axis);
  const Vec3 v[3] = {t.p0, t.p1, t.p2};
  BBox l, r;
  for (int i = 0; i < 3; ++i) {
    const Vec3& a = v[i];
    const Vec3& b = v[(i + 1) % 3];
    if (a[ax] <= pos) l.extend(a);
    if (a[ax] >= pos) r.extend(a);
    if ((a[ax] < pos && b[ax] > pos) || (a[ax] > pos && b[ax] < pos)) {
      Vec3 p = a + (b - a) * ((pos - a[ax]) / (b[ax] - a[ax]));
      p[ax] = pos;
      l.extend(p);
      r.extend(p);
    }
  }
  // A few ulps out (the crossings are rounded), then within the box and on
  // the plane's sides.
  auto finish = [&](BBox& x, bool is_left) {
    if (x.empty()) return;
    for (std::size_t a = 0; a < 3; ++a) {
      const float pad = kBoundsPadRelative * std::max(std::fabs(x.lo[a]), std::fabs(x.hi[a])) + kBoundsPadAbsolute;
      x.lo[a] = std::max(x.lo[a] - pad, box.lo[a]);
      x.hi[a] = std::min(x.hi[a] + pad, box.hi[a]);
    }
    if (is_left) x.hi[ax] = std::min(x.hi[ax], pos);
    else x.lo[ax] = std::max(x.lo[ax], pos);
    if (x.empty()) x = BBox{};
  };
  finish(l, true);
  finish(r, false);
  left = l;
  right = r;
}

void build_spatial_sah(std::span<const Triangle> tris, const BuildConfig& config, BinaryTree& out, LeafRule leaf) {
  config.validate();
  const std::size_t n = tris.size();
  ATRACER_CHECK(n < 0x7f800000u, "too many primitives for 32-bit references");
  out.nodes.clear();
  out.prim_ids.clear();
  out.depth = 0;
  out.leaves = 0;
  if (n == 0) return;
  Task root{0, 1, std::vector<Ref>(n)};
  for (std::size_t i = 0; i < n; ++i) root.refs[i].set(conservative_bounds(tris[i]), static_cast<std::uint32_t>(i));
  std::size_t budget = spatial_reference_limit(n) - n;
  out.prim_ids.reserve(n + budget);
  out.nodes.reserve(2 * (n + budget));
  const unsigned nb = config.bins;
  sah::Bins bins(nb);
  sah::SweepScratch sweep(nb);
  float root_area = 0.0f;
  std::vector<Task> stack;
  out.nodes.emplace_back();
  stack.push_back(std::move(root));
  while (!stack.empty()) {
    Task task = std::move(stack.back());
    stack.pop_back();
    out.depth = std::max(out.depth, task.depth);
    std::vector<Ref>& refs = task.refs;
    const auto count = static_cast<std::uint32_t>(refs.size());
    Box4 bounds, cbounds;
    for (const Ref& r : refs) {
      bounds.extend(r.lo, r.hi);
      cbounds.extend(sah::centre(r));
    }
    const BBox box = bounds.bbox();
    if (task.node == 0) root_area = box.half_area();
    out.nodes[task.node].bounds = box;
    auto make_leaf = [&] {
      BvhNode& node = out.nodes[task.node];
      node.first = static_cast<std::uint32_t>(out.prim_ids.size());
      node.count = count;
      for (const Ref& r : refs) out.prim_ids.push_back(r.id());
      ++out.leaves;
    };
    const bool may_leaf = count <= config.max_leaf;
    // Past the SAH depth limit a node is a leaf, whatever its count: a spatial
    // split's references could otherwise be median-split without end.
    if (task.depth >= kSahDepthLimit || (may_leaf && (!leaf.pack || count == 1))) {
      make_leaf();
      continue;
    }
    const unsigned node_bins = std::min(nb, std::max(8u, count));
    const sah::Binner binner(cbounds, node_bins);
    bins.reset(node_bins);
    binner.add(refs.data(), 0, count, bins);
    const sah::Split object = sah::best_split(config, bounds, cbounds, bins, sweep, leaf.pack);
    SpatialSplit spatial;
    if (budget > 0 && object.axis >= 0) {
      BBox overlap{max(object.left.bbox().lo, object.right.bbox().lo), min(object.left.bbox().hi, object.right.bbox().hi)};
      if (overlap.half_area() > kSpatialAlpha * root_area) spatial = best_spatial(tris, refs, box, config, leaf.pack);
    } else if (budget > 0 && object.axis < 0 && count > 1) {
      spatial = best_spatial(tris, refs, box, config, leaf.pack);
    }
    const float split_cost = std::min(object.cost, spatial.cost);
    if (may_leaf && config.cost_intersect * sah::sah_count(count, leaf.pack) <= split_cost) {
      make_leaf();
      continue;
    }
    std::vector<Ref> left, right;
    if (spatial.axis >= 0 && spatial.cost < object.cost) {
      const auto a = static_cast<std::size_t>(spatial.axis);
      for (const Ref& r : refs) {
        const BBox rb = box_of(r);
        if (rb.hi[a] <= spatial.plane) {
          left.push_back(r);
        } else if (rb.lo[a] >= spatial.plane) {
          right.push_back(r);
        } else {
          BBox lp, rp;
          split_bounds(tris[r.id()], rb, spatial.axis, spatial.plane, lp, rp);
          Ref x = r;
          if (!lp.empty()) { x.set(lp, r.id()); left.push_back(x); }
          if (!rp.empty()) { x.set(rp, r.id()); right.push_back(x); }
        }
      }
      const std::size_t sides = left.size() + right.size();
      const std::size_t added = sides > count ? sides - count : 0;
      if (left.empty() || right.empty() || added > budget) {
        left.clear();
        right.clear();
      } else {
        budget -= added;
      }
    }
    if (left.empty() && object.axis >= 0) {
      const sah::SideTest left_of(binner, object.axis, object.bin, node_bins);
      for (const Ref& r : refs) (left_of(r) ? left : right).push_back(r);
    }
    if (left.empty() || right.empty()) {
      // Coincident centroids, or no split: the object median (ties by id).
      left.clear();
      right.clear();
      const f4 e = cbounds.hi - cbounds.lo;
      const int a = max_axis(Vec3{e[0], e[1], e[2]});
      std::sort(refs.begin(), refs.end(), [a](const Ref& x, const Ref& y) {
        const float cx = sah::centre(x)[a], cy = sah::centre(y)[a];
        return cx < cy || (cx == cy && x.id() < y.id());
      });
      left.assign(refs.begin(), refs.begin() + count / 2);
      right.assign(refs.begin() + count / 2, refs.end());
    }
    const auto first = static_cast<std::uint32_t>(out.nodes.size());
    out.nodes[task.node].first = first;
    out.nodes[task.node].count = 0;
    out.nodes.emplace_back();
    out.nodes.emplace_back();
    std::vector<Ref>().swap(refs);
    // Smaller child first on the stack's top, as build_binned_sah.
    Task l{first, task.depth + 1, std::move(left)}, r{first + 1, task.depth + 1, std::move(right)};
    if (l.refs.size() < r.refs.size()) {
      stack.push_back(std::move(r));
      stack.push_back(std::move(l));
    } else {
      stack.push_back(std::move(l));
      stack.push_back(std::move(r));
    }
  }
  ATRACER_CHECK(out.depth <= kBinaryStackSize, "tree deeper than the traversal stack");
}

}  // namespace atracer
