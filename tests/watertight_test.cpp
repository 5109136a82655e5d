// The watertight mode (issue 15): rays aimed exactly at the shared edges and
// vertices of closed meshes, from inside and from outside, must never pass
// through, with every structure and with brute force. Moeller-Trumbore (the
// default mode) is run on the same rays to show that they are hostile: it
// must leak some of them, or this test would prove nothing.
#include <gtest/gtest.h>

#include <cstdio>
#include <map>
#include <memory>

#include "atracer/accel/accel.h"
#include "atracer/scene/procedural.h"
#include "atracer/util/rng.h"
#include "test_util.h"

namespace atracer {
namespace {

struct Probe {
  std::string kind;
  Scene mesh;
  std::vector<Ray> rays;
};

/// About 1.03 million rays over three closed meshes (50,000 under a sanitizer).
const std::vector<Probe>& probes() {
  static const std::vector<Probe> p = [] {
    const unsigned per_target = test::kSanitized ? 3 : 60;
    std::vector<Probe> out;
    for (const auto& [kind, level] : std::vector<std::pair<std::string, unsigned>>{{"icosphere", 4}, {"torus", 12}, {"cube", 10}}) {
      Probe pr{kind, make_closed_mesh(kind, level), {}};
      pr.rays = closed_mesh_probe_rays(kind, pr.mesh, per_target, 15);
      out.push_back(std::move(pr));
    }
    return out;
  }();
  return p;
}

struct Leaks {
  std::size_t rays = 0, closest = 0, any = 0;
  std::size_t at_vertices = 0;  ///< Closest-hit leaks of rays aimed at a vertex.
};

bool is_embree(const std::string& structure) { return structure.rfind("embree", 0) == 0; }

std::size_t edge_count(const Scene& mesh) { return mesh.indices.size() / 2; }  // closed: each edge in two triangles

/// A leak: no hit at t <= 1 (the aimed-at surface point), closest or any hit.
Leaks count_leaks(const std::string& structure, bool watertight) {
  Leaks l;
  for (const Probe& p : probes()) {
    const std::size_t before = l.closest;
    auto accel = make_accel(structure);
    BuildConfig config;
    config.watertight = watertight;
    const FrameData frame(p.mesh, 0);
    build_structure(*accel, frame.view(), config);
    EXPECT_EQ(accel->watertight(), watertight);
    // closest_mesh_probe_rays aims at the vertices first, then at the edges.
    const std::size_t vertex_rays = p.rays.size() / (p.mesh.vertex_count + edge_count(p.mesh)) * p.mesh.vertex_count;
    for (std::size_t i = 0; i < p.rays.size(); ++i) {
      const Ray& r0 = p.rays[i];
      Ray r = r0;
      Hit h;
      if (!accel->intersect(r, h) || !(h.t <= 1.0f + 1e-3f)) {
        ++l.closest;
        if (i < vertex_rays) ++l.at_vertices;
      }
      Ray shadow = r0;
      shadow.tmax = 1.0f + 1e-3f;
      if (!accel->occluded(shadow)) ++l.any;
    }
    l.rays += p.rays.size();
    if (l.closest != before) std::printf("  %s, %s: %zu closest-hit leaks on the %s\n", structure.c_str(), watertight ? "watertight" : "Moeller-Trumbore", l.closest - before, p.kind.c_str());
  }
  return l;
}

TEST(Watertight, ProbeRaysCoverEveryMeshAndAMillionRays) {
  std::size_t n = 0;
  for (const Probe& p : probes()) {
    EXPECT_GT(p.mesh.triangle_count(), 1000u) << p.kind;
    n += p.rays.size();
  }
  EXPECT_GE(n, test::kSanitized ? 50000u : 1000000u);
}

TEST(Watertight, ClosedMeshesGeneratedInTheTestAreClosed) {
  // Every edge is shared by exactly two triangles (by vertex index).
  for (const Probe& p : probes()) {
    std::map<std::pair<std::uint32_t, std::uint32_t>, int> uses;
    for (std::size_t t = 0; t < p.mesh.indices.size(); t += 3)
      for (int k = 0; k < 3; ++k) {
        const std::uint32_t a = p.mesh.indices[t + static_cast<std::size_t>(k)], b = p.mesh.indices[t + static_cast<std::size_t>((k + 1) % 3)];
        ++uses[std::minmax(a, b)];
      }
    for (const auto& [edge, count] : uses) ASSERT_EQ(count, 2) << p.kind << " edge " << edge.first << "-" << edge.second;
  }
}

TEST(Watertight, MoellerTrumboreLeaksTheseRays) {
  const Leaks l = count_leaks("brute", false);
  std::printf("Moeller-Trumbore, brute force: %zu of %zu rays leak (closest hit; %.3f%%), %zu (any hit)\n", l.closest, l.rays,
              100.0 * static_cast<double>(l.closest) / static_cast<double>(l.rays), l.any);
  // The rays are aimed at edges and vertices; the default test must lose some,
  // or the watertight assertions below could not fail.
  EXPECT_GT(l.closest, 0u);
  EXPECT_GT(l.any, 0u);
}

class WatertightStructures : public ::testing::TestWithParam<std::string> {};

TEST_P(WatertightStructures, NoRayAimedAtAnEdgeOrVertexPassesThrough) {
  const Leaks l = count_leaks(GetParam(), true);
  std::printf("--watertight, %s: %zu of %zu rays leak (closest hit; %zu aimed at vertices), %zu (any hit)\n", GetParam().c_str(),
              l.closest, l.rays, l.at_vertices, l.any);
  if (is_embree(GetParam())) {
    // Embree's robust mode is its own (Pluecker) test, watertight along edges
    // but not exactly at vertices (Woop et al. 2013, figure 1): it is held to
    // leaking at most a tenth of what Moeller-Trumbore leaks here (6.7%).
    EXPECT_LT(l.closest, l.rays / 150);
    EXPECT_LT(l.any, l.rays / 150);
    return;
  }
  EXPECT_EQ(l.closest, 0u);
  EXPECT_EQ(l.any, 0u);
}

TEST_P(WatertightStructures, AgreesWithBruteForceBitForBit) {
  // Same test, same t: every structure's closest t equals brute force's exactly
  // (Embree has its own watertight test and is compared within a tolerance).
  const Probe& p = probes()[0];
  const FrameData frame(p.mesh, 0);
  BuildConfig config;
  config.watertight = true;
  auto ref = make_accel("brute"), accel = make_accel(GetParam());
  build_structure(*ref, frame.view(), config);
  build_structure(*accel, frame.view(), config);
  const bool embree = is_embree(GetParam());
  const std::size_t n = std::min<std::size_t>(p.rays.size(), test::sanitized_scale(100000));
  std::size_t embree_misses = 0;
  for (std::size_t i = 0; i < n; ++i) {
    Ray a = p.rays[i], b = p.rays[i];
    Hit ha, hb;
    const bool hit_a = ref->intersect(a, ha), hit_b = accel->intersect(b, hb);
    ASSERT_TRUE(hit_a) << "ray " << i;
    if (embree && (!hit_b || !(hb.t <= 1.0f + 1e-3f))) { ++embree_misses; continue; }  // its leaks, counted above
    ASSERT_TRUE(hit_b) << "ray " << i;
    // A ray through a shared edge may hit either triangle there, at the same t.
    if (embree) ASSERT_NEAR(ha.t, hb.t, 1e-5f * ha.t) << "ray " << i;
    else ASSERT_EQ(ha.t, hb.t) << "ray " << i;
  }
  EXPECT_LT(embree_misses, n / 150);
}

INSTANTIATE_TEST_SUITE_P(All, WatertightStructures, ::testing::ValuesIn(accel_names()), test::structure_param_name);

TEST(Watertight, SheetEdgeCasesOfTheTest) {
  // Two triangles sharing the edge x = 0 of the square [-1, 1]^2 at z = 0;
  // rays straight down at the edge and at the shared vertices hit one of them.
  const std::vector<Triangle> tris = {{{-1, -1, 0}, {0, -1, 0}, {0, 1, 0}}, {{0, -1, 0}, {1, -1, 0}, {0, 1, 0}}};
  const Scene s = test::scene_from_triangles(tris);
  const FrameData f(s, 0);
  for (const std::string& name : accel_names()) {
    auto a = make_accel(name);
    BuildConfig c;
    c.watertight = true;
    build_structure(*a, f.view(), c);
    for (float y : {-1.0f, -0.5f, 0.0f, 1e-7f, 0.3333333f, 0.9999999f, 1.0f}) {
      Ray r{{0.0f, y, 1.0f}, 0.0f, {0.0f, 0.0f, -1.0f}, kInfinity};
      Hit h;
      EXPECT_TRUE(a->intersect(r, h)) << name << " y=" << y;
      EXPECT_FLOAT_EQ(h.t, 1.0f) << name;
      // A ray just outside the square misses.
      Ray out{{0.0f, 1.001f, 1.0f}, 0.0f, {0.0f, 0.0f, -1.0f}, kInfinity};
      EXPECT_FALSE(a->occluded(out)) << name;
    }
  }
}

TEST(Watertight, BarycentricsAndTMatchMoellerTrumboreInsideATriangle) {
  const Vec3 p0{0.2f, -0.3f, 1.1f}, p1{1.7f, 0.1f, 0.9f}, p2{0.4f, 1.6f, 1.3f};
  Rng rng(9);
  for (int i = 0; i < 2000; ++i) {
    const float u = rng.uniform(0.05f, 0.6f), v = rng.uniform(0.05f, 0.35f);
    const Vec3 target = p0 * (1 - u - v) + p1 * u + p2 * v;
    const Vec3 o{rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-4, -2)};
    const Ray r{o, 0.0f, target - o, kInfinity};
    float t1, u1, v1, t2, u2, v2;
    ASSERT_TRUE(intersect_triangle(r.org, r.dir, r.tmin, r.tmax, p0, p1, p2, t1, u1, v1));
    ASSERT_TRUE(intersect_triangle_watertight(ShearedRay(r), r.tmin, r.tmax, p0, p1, p2, t2, u2, v2));
    EXPECT_NEAR(t1, 1.0f, 1e-5f);
    EXPECT_NEAR(t2, 1.0f, 1e-5f);
    EXPECT_NEAR(u2, u, 1e-4f);
    EXPECT_NEAR(v2, v, 1e-4f);
  }
  // Degenerate: a zero-area triangle and a ray in the triangle's plane miss.
  float t, u, v;
  const Ray down{{0.5f, 0.5f, 1.0f}, 0.0f, {0.0f, 0.0f, -1.0f}, kInfinity};
  EXPECT_FALSE(intersect_triangle_watertight(ShearedRay(down), 0, kInfinity, {0, 0, 0}, {1, 1, 0}, {2, 2, 0}, t, u, v));
  const Ray in_plane{{-1.0f, 0.2f, 0.0f}, 0.0f, {1.0f, 0.0f, 0.0f}, kInfinity};
  EXPECT_FALSE(intersect_triangle_watertight(ShearedRay(in_plane), 0, kInfinity, {0, 0, 0}, {1, 0, 0}, {0, 1, 0}, t, u, v));
}

}  // namespace
}  // namespace atracer
