#pragma once
// What forged_structure_test forges with: the checksum recomputed as the
// format does, where each saved structure's fields lie in its file, and the
// tester's forgeries of boxes, planes, axes, ids and meshes.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <string>
#include <utility>
#include <vector>

#include <xxhash.h>

#include "atracer/accel/serialize.h"
#include "atracer/scene/procedural.h"
#include "conformance.h"
#include "test_util.h"

namespace atracer::test {
/// The checksum recomputed after a forgery, as save_structure computes it.
inline std::string reseal(std::string file) {
  XXH3_state_t* state = XXH3_createState();
  XXH3_64bits_reset(state);
  XXH3_64bits_update(state, file.data(), kStructureHeaderBytes - 8);
  XXH3_64bits_update(state, file.data() + kStructureHeaderBytes, file.size() - kStructureHeaderBytes);
  const std::uint64_t h = XXH3_64bits_digest(state);
  XXH3_freeState(state);
  std::memcpy(file.data() + kStructureHeaderBytes - 8, &h, sizeof h);
  return file;
}

template <class T>
inline T get(const std::string& s, std::size_t at) {
  T v;
  std::memcpy(&v, s.data() + at, sizeof v);
  return v;
}
template <class T>
inline void put(std::string& s, std::size_t at, T v) {
  std::memcpy(s.data() + at, &v, sizeof v);
}

/// Where a saved structure's fields lie in the file (offsets from its start;
/// the layouts of Bvh::save, PackedTree::save_tree and BruteForce::save).
struct Layout {
  std::size_t nodes = 0, node_bytes = 0;  ///< Node count, bytes per node (first node at kStructureHeaderBytes + 8).
  std::size_t ids_at = 0, ids = 0;        ///< The first triangle id, the id count.
  std::size_t leaves_at = 0;              ///< The saved leaf count (0: none, brute).
  std::size_t references_at = 0;          ///< The kd-tree's reference count (0: none).
};

inline Layout layout_of(const Accel& accel, const std::string& file) {
  const std::string name = accel.name();
  Layout l;
  std::size_t at = kStructureHeaderBytes;
  if (name != "brute") {
    l.nodes = get<std::uint64_t>(file, at);
    EXPECT_EQ(l.nodes, accel.node_count());
    l.node_bytes = accel.memory().node_bytes / std::max<std::size_t>(1, accel.node_count());
    at += 8 + l.nodes * l.node_bytes;
  }
  if (name != "bvh") at += 1;  // PackedTriangles' layout flag
  l.ids = get<std::uint64_t>(file, at);
  l.ids_at = at + 8;
  at = l.ids_at + 4 * l.ids;
  if (name == "brute") return l;
  if (name != "bvh" && name != "sbvh" && name != "bvh8") at += sizeof(BBox);
  l.leaves_at = at;
  if (name == "kdtree") l.references_at = at + 8;
  return l;
}

struct Saved {
  std::string structure;
  std::uint64_t seed;
  Scene scene;
  FrameData data;
  std::string file;
  Layout layout;
  Saved(const std::string& name, std::size_t triangles, std::uint64_t seed_)
      : structure(name), seed(seed_), scene(make_random_triangles(triangles, seed_)), data(scene, 0) {
    auto accel = make_accel(name);
    accel->build(data.view(), BuildConfig{});
    file = save_structure(*accel, data.view(), BuildConfig{});
    layout = layout_of(*accel, file);
  }
  std::unique_ptr<Accel> load(const std::string& forged, const std::string& path) const {
    return load_structure(forged, path, data.view());
  }
};

inline std::vector<std::string> saveable_structures() {
  std::vector<std::string> out;
  for (const auto& n : accel_names())
    if (make_accel(n)->supports_save()) out.push_back(n);
  return out;
}

inline std::size_t hits(const Accel& a, const std::vector<Ray>& rays) {
  std::size_t n = 0;
  for (Ray r : rays) {
    Hit h;
    n += a.intersect(r, h) ? 1 : 0;
  }
  return n;
}

/// Closest hits and occlusion of `a` equal brute force's on 400 of the
/// conformance rays (every 25th: each ray class).
inline void expect_brute_answers(const Accel& a, const Saved& s, const std::string& what) {
  SCOPED_TRACE(what);
  auto brute = make_accel("brute");
  brute->build(s.data.view(), BuildConfig{});
  const std::vector<Ray> rays = conformance_rays(s.data.view(), s.scene.camera, 43);
  std::size_t hit = 0, wrong = 0;
  for (std::size_t i = 0; i < rays.size(); i += 25) {
    Ray r = rays[i], rb = rays[i];
    Hit h, hb;
    const bool got = a.intersect(r, h);
    brute->intersect(rb, hb);
    hit += got ? 1 : 0;
    wrong += (got != hb.valid() || h.t != hb.t || h.prim != hb.prim || a.occluded(rays[i]) != hb.valid()) ? 1 : 0;
  }
  EXPECT_EQ(wrong, 0u) << "of 400 rays";
  EXPECT_GT(hit, 40u);
}

/// The tester's forgeries of boxes, planes, axes and ids, each resealed:
/// `name: file`. Node fields at the offsets of each node struct (bvh/binned_sah.h,
/// sbvh.h, bvh8.h, bih.h, sbih.h, sbih2.h).
inline std::vector<std::pair<std::string, std::string>> geometry_forgeries(const Saved& s) {
  const Layout& l = s.layout;
  const std::string structure = s.structure;
  std::vector<std::pair<std::string, std::string>> out;
  auto each_node = [&](const char* what, auto&& fn) {
    std::string f = s.file;
    for (std::size_t k = 0; k < l.nodes; ++k) fn(f, kStructureHeaderBytes + 8 + k * l.node_bytes);
    out.emplace_back(what, reseal(f));
  };
  if (structure == "bvh") {
    each_node("boxes zeroed", [](std::string& f, std::size_t at) { std::fill_n(f.begin() + static_cast<std::ptrdiff_t>(at), sizeof(BBox), '\0'); });
    each_node("lo.x +inf", [](std::string& f, std::size_t at) { put<float>(f, at, kInfinity); });
    each_node("boxes shrunk to their centres", [](std::string& f, std::size_t at) {
      const BBox b = get<BBox>(f, at);
      put<BBox>(f, at, BBox(b.center(), b.center()));
    });
  } else if (structure == "sbvh" || structure == "bvh8") {
    const std::size_t w = structure == "sbvh" ? 4 : 8;  // float bounds[6][w] first
    auto slots = [w](auto&& fn) {
      return [w, fn](std::string& f, std::size_t at) {
        for (std::size_t c = 0; c < w; ++c)
          if (get<float>(f, at + 4 * c) != kInfinity) fn(f, at, c);  // a slot in use (an empty one's box must stay empty)
      };
    };
    each_node("boxes zeroed", slots([w](std::string& f, std::size_t at, std::size_t c) {
      for (std::size_t r = 0; r < 6; ++r) put<float>(f, at + 4 * (r * w + c), 0.0f);
    }));
    each_node("lo.x +inf", slots([](std::string& f, std::size_t at, std::size_t c) { put<float>(f, at + 4 * c, kInfinity); }));
  } else if (structure == "bih") {  // word (axis: bits 0-1, 3 a leaf), clip[2]
    auto inner = [](auto&& fn) {
      return [fn](std::string& f, std::size_t at) {
        if (const auto word = get<std::uint32_t>(f, at); (word & 3u) != 3u) fn(f, at, word);
      };
    };
    each_node("axes rotated", inner([](std::string& f, std::size_t at, std::uint32_t word) {
      put<std::uint32_t>(f, at, (word & ~3u) | (((word & 3u) + 1) % 3));
    }));
    each_node("clip planes swapped", inner([](std::string& f, std::size_t at, std::uint32_t) {
      const float left = get<float>(f, at + 4);
      put<float>(f, at + 4, get<float>(f, at + 8));
      put<float>(f, at + 8, left);
    }));
    each_node("clip planes -inf, +inf", inner([](std::string& f, std::size_t at, std::uint32_t) {
      put<float>(f, at + 4, -kInfinity);
      put<float>(f, at + 8, kInfinity);
    }));
  } else if (structure == "sbih") {  // min[3], max[3], ref, data (bit 31: a leaf; bits 0-1: the axis)
    each_node("axes rotated and planes swapped", [](std::string& f, std::size_t at) {
      const auto data = get<std::uint32_t>(f, at + 28);
      if (data & 0x80000000u) return;
      put<std::uint32_t>(f, at + 28, (data & ~3u) | (((data & 3u) + 1) % 3));
      for (std::size_t i = 0; i < 3; ++i) {
        const float lo = get<float>(f, at + 4 * i);
        put<float>(f, at + 4 * i, get<float>(f, at + 12 + 4 * i));
        put<float>(f, at + 12 + 4 * i, lo);
      }
    });
  } else if (structure.starts_with("sbih2")) {  // min[K], max[K], ref[K], count[K] (axis: count[0]'s bits 30-31)
    const std::size_t k = l.node_bytes / 16;
    each_node("axes rotated", [k](std::string& f, std::size_t at) {
      const auto c0 = get<std::uint32_t>(f, at + 12 * k);
      put<std::uint32_t>(f, at + 12 * k, (c0 & 0x3fffffffu) | ((((c0 >> 30) + 1) % 3) << 30));
    });
    each_node("intervals swapped", [k](std::string& f, std::size_t at) {
      for (std::size_t c = 0; c < k; ++c) {
        const float lo = get<float>(f, at + 4 * c);
        put<float>(f, at + 4 * c, get<float>(f, at + 4 * (k + c)));
        put<float>(f, at + 4 * (k + c), lo);
      }
    });
    each_node("intervals +inf, -inf", [k](std::string& f, std::size_t at) {
      for (std::size_t c = 0; c < k; ++c) {
        put<float>(f, at + 4 * c, kInfinity);
        put<float>(f, at + 4 * (k + c), -kInfinity);
      }
    });
  }
  // Every structure: the ids reversed (still each triangle once), and a file
  // built for another mesh of the same counts with this mesh's hash.
  std::string f = s.file;
  std::vector<std::size_t> lanes;
  for (std::size_t i = 0; i < l.ids; ++i)
    if (get<std::uint32_t>(f, l.ids_at + 4 * i) != kInvalidId) lanes.push_back(l.ids_at + 4 * i);
  for (std::size_t i = 0; i < lanes.size(); ++i) put(f, lanes[i], get<std::uint32_t>(s.file, lanes[lanes.size() - 1 - i]));
  out.emplace_back("ids reversed", reseal(f));
  const Saved other(structure, s.data.view().triangle_count(), 1000 + s.seed);
  f = other.file;
  std::memcpy(f.data() + 48, s.file.data() + 48, 8);  // the scene hash
  out.emplace_back("built for another mesh", reseal(f));
  return out;
}

}  // namespace atracer::test
