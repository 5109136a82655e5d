#include "atracer/accel/accel.h"

#include <cmath>
#include <functional>
#include <utility>

#include "atracer/accel/brute/brute.h"
#include "atracer/accel/bih/bih.h"
#include "atracer/accel/bvh/bvh.h"
#include "atracer/accel/bvh8/bvh8.h"
#include "atracer/accel/kdtree/kdtree.h"
#include "atracer/accel/sbih/sbih.h"
#include "atracer/accel/sbih2/sbih2.h"
#include "atracer/accel/sbvh/sbvh.h"
#ifdef ATRACER_HAVE_EMBREE
#include "atracer/accel/embree/embree.h"
#endif
#include "atracer/util/blob.h"
#include "atracer/util/error.h"
#include "atracer/util/parse.h"

namespace atracer {

void BuildConfig::validate() const {
  if (bins < 2 || bins > 4096) throw Error("bins (-bn) must be in [2, 4096], got " + std::to_string(bins));
  if (max_leaf < 1 || max_leaf > 1024) throw Error("max leaf triangles (-mlt) must be in [1, 1024], got " + std::to_string(max_leaf));
  if (!(cost_traversal > 0) || !(cost_intersect > 0) || !std::isfinite(cost_traversal) || !std::isfinite(cost_intersect))
    throw Error("SAH costs must be positive and finite");
  if (threads < 1 || threads > kMaxThreads)
    throw Error("build threads must be in [1, " + std::to_string(kMaxThreads) + "] (kMaxThreads), got " + std::to_string(threads));
  bool known_split = false;
  for (FourWaySplit r : {FourWaySplit::thesis, FourWaySplit::optimal, FourWaySplit::interval, FourWaySplit::visit, FourWaySplit::wide,
                         FourWaySplit::binary})
    known_split = known_split || split == r;
  if (!known_split)
    throw Error("unknown split rule " + std::to_string(static_cast<unsigned>(split)) + " (the rules: " + kFourWaySplitNames + ")");
  if (leaf_layout != LeafLayout::copy && leaf_layout != LeafLayout::index)
    throw Error("unknown leaf layout " + std::to_string(static_cast<unsigned>(leaf_layout)) + " (the layouts: copy or index)");
  if (quality != BuildQuality::medium && quality != BuildQuality::high && quality != BuildQuality::automatic)
    throw Error("unknown build quality " + std::to_string(static_cast<unsigned>(quality)) + " (the qualities: medium, high or auto)");
}

bool parse_build_quality(std::string_view name, BuildQuality& out) {
  if (name == "medium") out = BuildQuality::medium;
  else if (name == "high") out = BuildQuality::high;
  else if (name == "auto") out = BuildQuality::automatic;
  else return false;
  return true;
}

const char* build_quality_name(BuildQuality quality) {
  switch (quality) {
    case BuildQuality::medium: return "medium";
    case BuildQuality::high: return "high";
    case BuildQuality::automatic: return "auto";
  }
  return "?";
}

bool parse_four_way_split(std::string_view name, FourWaySplit& out) {
  for (FourWaySplit r : {FourWaySplit::thesis, FourWaySplit::optimal, FourWaySplit::interval, FourWaySplit::visit, FourWaySplit::wide,
                         FourWaySplit::binary})
    if (name == four_way_split_name(r)) {
      out = r;
      return true;
    }
  return false;
}

bool parse_leaf_layout(std::string_view name, LeafLayout& out) {
  if (name == "copy") out = LeafLayout::copy;
  else if (name == "index") out = LeafLayout::index;
  else return false;
  return true;
}

const char* four_way_split_name(FourWaySplit rule) {
  switch (rule) {
    case FourWaySplit::thesis: return "thesis";
    case FourWaySplit::optimal: return "optimal";
    case FourWaySplit::interval: return "interval";
    case FourWaySplit::visit: return "visit";
    case FourWaySplit::wide: return "wide";
    case FourWaySplit::binary: return "binary";
  }
  return "?";
}

void Accel::intersect_batch(std::span<Ray> rays, std::span<Hit> hits, TraversalStats* stats) const {
  for (std::size_t i = 0; i < rays.size(); ++i) intersect(rays[i], hits[i], stats);
}

void Accel::occluded_batch(std::span<const Ray> rays, std::span<std::uint8_t> out, TraversalStats* stats) const {
  for (std::size_t i = 0; i < rays.size(); ++i) out[i] = occluded(rays[i], stats) ? 1 : 0;
}

void Accel::save(BlobWriter&) const {
  throw Error("structure '" + name() + "' cannot be saved" +
              (name().rfind("embree", 0) == 0 ? std::string(" (Embree has no way to export its BVH; its issue #137)") : std::string()));
}

void Accel::load(BlobReader&, const BuildConfig&, const SceneView&) {
  throw Error("structure '" + name() + "' cannot be loaded from a file");
}

namespace {

struct Entry {
  const char* name;
  const char* alias;
  std::function<std::unique_ptr<Accel>()> make;
};

/// A new structure adds one line here (and its folder under accel/).
const std::vector<Entry>& registry() {
  static const std::vector<Entry> entries = {
      {"brute", nullptr, [] { return std::make_unique<BruteForce>(); }},
      {"bvh", nullptr, [] { return std::make_unique<Bvh>(); }},
      {"sbvh", "qbvh", [] { return std::make_unique<Sbvh>(); }},
      {"bvh8", nullptr, [] { return std::make_unique<Bvh8>(); }},
      {"bih", nullptr, [] { return std::make_unique<Bih>(); }},
      {"sbih", nullptr, [] { return std::make_unique<Sbih>(); }},
      {"sbih2", nullptr, [] { return std::make_unique<Sbih2>(); }},
      {"sbih2x8", nullptr, [] { return std::make_unique<Sbih2x8>(); }},
      {"sbih2x16", nullptr, [] { return std::make_unique<Sbih2x16>(); }},
      {"kdtree", nullptr, [] { return std::make_unique<KdTree>(); }},
#ifdef ATRACER_HAVE_EMBREE
      {"embree", nullptr, [] { return std::make_unique<EmbreeAccel>(EmbreeQuality::Medium); }},
      {"embree-low", nullptr, [] { return std::make_unique<EmbreeAccel>(EmbreeQuality::Low); }},
      {"embree-high", nullptr, [] { return std::make_unique<EmbreeAccel>(EmbreeQuality::High); }},
#endif
  };
  return entries;
}

}  // namespace

std::unique_ptr<Accel> make_accel(const std::string& name) {
  for (const Entry& e : registry())
    if (name == e.name || (e.alias && name == e.alias)) return e.make();
#ifndef ATRACER_HAVE_EMBREE
  if (name.rfind("embree", 0) == 0)
    throw Error("structure '" + name + "' is unavailable: this build has no Embree (install libembree-dev and rebuild)");
#endif
  std::string known;
  for (const auto& n : accel_names()) known += (known.empty() ? "" : ", ") + n;
  throw Error("unknown structure " + quote_token(name) + " (known: " + known + ")");
}

std::vector<std::string> accel_names() {
  std::vector<std::string> names;
  for (const Entry& e : registry()) names.emplace_back(e.name);
  return names;
}

void build_structure(Accel& a, const SceneView& view, const BuildConfig& config) {
  try {
    a.build(view, config);
  } catch (const std::bad_alloc&) {
    throw Error(a.name() + ": out of memory building the structure for " + std::to_string(view.triangle_count()) +
                " triangles (MemAvailable, ulimit -v, $ATRACER_MEMORY_LIMIT)");
  }
}

}  // namespace atracer
