// The catalog's forest (issue 44): a scene of instances alone
// (Instancing::soupless), traced through two levels and shaded through its
// instances (InstancedFrame). A small forest of a generated mesh answers as
// brute force on its flattened soup on every path and bottom structure;
// shading a hit reads what the soup would; its images equal the soup's,
// bit for bit on any thread count; and its limits are errors.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <utility>

#include "atracer/accel/accel.h"
#include "atracer/accel/two_level/instanced_accel.h"
#include "atracer/anim/updater.h"
#include "atracer/render/integrators.h"
#include "atracer/scene/catalog.h"
#include "atracer/scene/forest.h"
#include "atracer/scene/instanced_frame.h"
#include "atracer/scene/instancing.h"
#include "atracer/scene/procedural.h"
#include "test_util.h"
#include "two_level_util.h"

namespace atracer::test {
namespace {

/// A forest of `instances` copies of 60 random triangles over 3 frames, from a catalog.
Scene small_forest(unsigned instances, const LoadOptions& options = {}) {
  const Catalog c = Catalog::parse(R"({"scenes": {
      "tiny": {"generator": "random", "params": {"triangles": 60, "seed": 3}},
      "test": {"generator": "forest", "params": {"mesh": "tiny", "instances": )" +
                                       std::to_string(instances) + R"(, "frames": 3, "seed": 5}}}})",
                                   "test catalog");
  return c.load("test", "", options);
}


// The forest stores no soup: its instances (the ground and 30 copies) are
// its triangles. Every bottom structure, and Embree's two levels, answers
// as brute force on the flattened soup frame by frame (a build at frames 0
// and 2, a refit at 1), single rays and batches, closest and any hit, with
// the Moeller-Trumbore and the watertight test; and a hit's instance is
// the one whose triangles hold it.
TEST(Forest, EveryStructureAnswersAsBruteForceOnTheFlattenedSoup) {
  const Scene scene = small_forest(30);
  ASSERT_TRUE(scene.instancing && scene.instancing->soupless);
  const Instancing& inst = *scene.instancing;
  EXPECT_EQ(scene.triangle_count(), 0u);
  EXPECT_EQ(inst.instances.size(), 31u);
  EXPECT_EQ(inst.meshes.size(), 2u);
  EXPECT_EQ(scene.world_triangle_count(), 30u * 60u + 2u);
  LoadOptions flat_options;
  flat_options.flatten = true;
  const Scene flat = small_forest(30, flat_options);
  ASSERT_FALSE(flat.instancing);
  ASSERT_EQ(flat.triangle_count(), scene.world_triangle_count());
  const std::vector<std::uint32_t> owner = instance_owners(inst);
  std::vector<std::string> structures = bottom_levels();
  for (const std::string& n : accel_names())
    if (n == "embree") structures.push_back(n);
  for (const std::string& structure : structures)
    for (const bool watertight : {false, true}) {
      SCOPED_TRACE(structure + (watertight ? " watertight" : ""));
      auto accel = make_scene_accel(scene, structure);
      auto* two = dynamic_cast<TwoLevelAccel*>(accel.get());
      ASSERT_NE(two, nullptr);
      BuildConfig config;
      config.watertight = watertight;
      SoupCounts counts, batch;
      for (std::size_t f = 0; f < 3; ++f) {
        const FrameData frame(scene, f), soup(flat, f);
        if (f == 1) accel->refit(frame.view());
        else build_structure(*accel, frame.view(), config);
        const std::vector<Ray> rays = rays_into(frame.view().bounds(), sanitized_scale(400, 4), 11 + f);
        compare_with_soup(*accel, soup.view(), rays, [&](std::uint32_t p) { return owner[p]; }, counts);
        compare_batch_with_soup(*accel, soup.view(), rays, [&](std::uint32_t p) { return owner[p]; }, batch);
      }
      EXPECT_GT(counts.hits, counts.compared / 4);
      EXPECT_LE(counts.other, allowed_other(counts.compared)) << counts.other << " of " << counts.compared;
      EXPECT_LE(batch.other, allowed_other(batch.compared)) << batch.other << " of " << batch.compared;
    }
}

// The traversal counters count each world ray once, as for a soup, single
// rays and batches alike, however many instances a ray enters (each mesh's
// structure counts the rays that enter its instances).
TEST(Forest, CountsEachWorldRayOnce) {
  if (!ATRACER_STATS) GTEST_SKIP() << "built without traversal counters";
  const Scene scene = small_forest(30);
  const FrameData frame(scene, 0);
  auto accel = make_scene_accel(scene, "bvh8");
  build_structure(*accel, frame.view(), BuildConfig{});
  std::vector<Ray> rays = rays_into(frame.view().bounds(), 64, 4);
  TraversalStats single, batch;
  for (const Ray& r : rays) {
    Ray a = r;
    Hit h;
    accel->intersect(a, h, &single);
    accel->occluded(r, &single);
  }
  std::vector<Hit> hits(rays.size());
  std::vector<std::uint8_t> occluded(rays.size());
  accel->occluded_batch(rays, occluded, &batch);
  accel->intersect_batch(rays, hits, &batch);
  EXPECT_EQ(single.rays, 2 * rays.size());
  EXPECT_EQ(batch.rays, 2 * rays.size());
  EXPECT_GT(single.nodes_visited, 0u);
}

/// An OBJ grid of 3 x 3 quads with texture coordinates and tilted normals.
std::string write_grid_obj(const std::string& dir) {
  std::string path = dir + "/grid.obj";
  std::ofstream out(path);
  for (int z = 0; z < 4; ++z)
    for (int x = 0; x < 4; ++x) {
      out << "v " << x << " " << 0.3 * ((x * 7 + z * 3) % 4) << " " << z << "\n";
      out << "vt " << x / 3.0 << " " << z / 3.0 << "\n";
      out << "vn " << 0.2 * (x - 1.5) << " 1 " << 0.3 * (z - 1.5) << "\n";
    }
  for (int z = 0; z < 3; ++z)
    for (int x = 0; x < 3; ++x) {
      const int a = 1 + z * 4 + x, b = a + 1, c = a + 5, d = a + 4;
      out << "f " << a << "/" << a << "/" << a << " " << b << "/" << b << "/" << b << " " << c << "/" << c << "/" << c << "\n";
      out << "f " << a << "/" << a << "/" << a << " " << c << "/" << c << "/" << c << " " << d << "/" << d << "/" << d << "\n";
    }
  return path;
}

// Shading a hit reads through the instances what the flattened soup
// stores: the same world triangle and facet normal (bit for bit), the same
// material, and the same shading normal and texture coordinates (within
// rounding) at any point of every triangle: for a mesh with the file's
// normals and coordinates (the ground, without any, samples at (0, 0) in
// both), and for a smooth mesh whose normals are recomputed. The frame's
// box (the instances' boxes) holds the soup's.
TEST(Forest, ShadesThroughTheInstancesAsTheFlattenedSoup) {
  ForestParams p;
  p.instances = 7;
  p.frames = 2;
  const Scene grid = load_scene_path(write_grid_obj(temp_dir("forest_shading")));
  ASSERT_FALSE(grid.normal_indices.empty());
  ASSERT_FALSE(grid.texcoord_indices.empty());
  Scene torus = make_closed_mesh("torus", 3);
  torus.smooth = true;
  for (const Scene* mesh : {&grid, static_cast<const Scene*>(&torus)}) {
    SCOPED_TRACE(mesh->name);
    const Scene scene = make_forest(*mesh, p);
    Scene flat = scene;
    flatten_instances(flat);
    ASSERT_EQ(flat.triangle_count(), 7u * mesh->triangle_count() + 2u);
    ASSERT_FALSE(flat.normal_indices.empty());
    EXPECT_EQ(flat.texcoord_indices.empty(), mesh == &torus);
    Rng rng(9);
    for (std::size_t f = 0; f < 2; ++f) {
      const FrameData a(scene, f), b(flat, f);
      const SceneView va = a.view(), vb = b.view();
      ASSERT_NE(va.instanced, nullptr);
      EXPECT_EQ(va.world_triangle_count(), vb.triangle_count());
      EXPECT_TRUE(va.bounds().contains(vb.bounds())) << "the instances' boxes hold their triangles";
      std::size_t smooth = 0;
      for (std::uint32_t t = 0; t < vb.triangle_count(); ++t) {
        const Triangle ta = va.instanced->triangle(t), tb = vb.triangle(t);
        ASSERT_EQ(ta.p0, tb.p0) << t;
        ASSERT_EQ(ta.p1, tb.p1) << t;
        ASSERT_EQ(ta.p2, tb.p2) << t;
        EXPECT_EQ(geometric_normal(va, t), geometric_normal(vb, t));
        EXPECT_EQ(va.instanced->material(t), flat.material_ids[t]);
        Hit hit;
        hit.prim = t;
        hit.u = 0.7f * rng.uniform();
        hit.v = (1 - hit.u) * rng.uniform();
        const Vec3 ng = geometric_normal(vb, t);
        const Vec3 na = shading_normal(va, hit, ng), nb = shading_normal(vb, hit, ng);
        EXPECT_NEAR(length(na - nb), 0.0f, 1e-5f) << t;
        smooth += length(na - ng) > 1e-3f;
        Vec2 uv;
        const bool has_uv = va.instanced->texcoord(hit, uv);
        EXPECT_EQ(has_uv, !vb.texcoord_indices.empty()) << t;
        if (has_uv) {
          const std::uint32_t* ti = &vb.texcoord_indices[3 * t];
          const Vec2 want = vb.texcoords[ti[0]] * (1 - hit.u - hit.v) + vb.texcoords[ti[1]] * hit.u + vb.texcoords[ti[2]] * hit.v;
          EXPECT_NEAR(uv.x, want.x, 1e-6f) << t;
          EXPECT_NEAR(uv.y, want.y, 1e-6f) << t;
        }
      }
      EXPECT_GT(smooth, vb.triangle_count() / 2) << "the copies shade with vertex normals";
    }
  }
}

// Its images: raycast and AO frames through two levels (bvh8) equal brute
// force's on the flattened soup but for the few pixels whose rays pass an
// edge between instances, and are bit-identical on one and three threads.
TEST(Forest, RendersAsTheFlattenedSoupOnAnyThreadCount) {
  const Scene scene = small_forest(20);
  LoadOptions flat_options;
  flat_options.flatten = true;
  const Scene flat = small_forest(20, flat_options);
  const FrameData a(scene, 1), b(flat, 1);
  auto two = make_scene_accel(scene, "bvh8");
  auto brute = make_accel("brute");
  build_structure(*two, a.view(), BuildConfig{});
  build_structure(*brute, b.view(), BuildConfig{});
  const RenderContext ca(*two, scene, a.view(), scene.camera), cb(*brute, flat, b.view(), flat.camera);
  // The instances' boxes are a little larger than their triangles' (a turned box's corners).
  EXPECT_GE(ca.diagonal, cb.diagonal);
  EXPECT_LE(ca.diagonal, 1.5f * cb.diagonal);
  for (const char* mode : {"raycast", "ao"}) {
    SCOPED_TRACE(mode);
    const auto integrator = make_integrator(mode);
    RenderSettings rs;
    rs.width = rs.height = kSanitized ? 24 : 64;
    const RenderResult one = render(ca, *integrator, rs), soup = render(cb, *integrator, rs);
    rs.threads = 3;
    const RenderResult three = render(ca, *integrator, rs);
    EXPECT_EQ(one.image.rgb, three.image.rgb);
    std::size_t differ = 0, lit = 0;
    for (std::size_t i = 0; i < one.image.rgb.size(); ++i) {
      differ += one.image.rgb[i] != soup.image.rgb[i];
      lit += one.image.rgb[i] > 60;
    }
    EXPECT_LE(differ, one.image.rgb.size() / 100) << differ << " of " << one.image.rgb.size() << " channels differ";
    EXPECT_GT(lit, one.image.rgb.size() / 4) << "the forest is in view";
  }
}

// The updater builds the forest's two meshes once, at the first frame:
// later frames move a tenth of the instances, which costs the top level
// alone; its stats count the instances' triangles.
TEST(Forest, BuildsItsMeshesOnceAndCountsTheInstancesTriangles) {
  const Scene scene = small_forest(40);
  StructureUpdater updater(scene, "bvh", BuildConfig{}, RebuildPolicy::parse("1"));
  for (std::size_t f = 0; f < 3; ++f) {
    const UpdateStats s = updater.update(f);
    EXPECT_EQ(s.meshes_built, f == 0 ? 2u : 0u) << f;
    EXPECT_EQ(s.triangles, 40u * 60u + 2u);
  }
  // Frames differ: some instances move (and the still ones stay).
  const FrameData f0(scene, 0), f1(scene, 1);
  std::size_t moved = 0;
  for (std::size_t i = 1; i < f0.view().instanced->transforms().size(); ++i)
    moved += f0.view().instanced->transforms()[i].m[1][3] != f1.view().instanced->transforms()[i].m[1][3];
  EXPECT_GT(moved, 0u);
  EXPECT_LT(moved, 40u);
}

// The forest's limits are errors that say what to change: no instances,
// more triangles than a hit can number (before anything is allocated), and
// instances placed beyond the coordinate range (a mesh 2e9 across).
TEST(Forest, RefusesWhatItCannotTrace) {
  const Scene mesh = make_random_triangles(100, 1);
  ForestParams p;
  p.instances = 0;
  expect_error([&] { make_forest(mesh, p); }, {"forest: instances must be in [1, 1000000]"});
  p.instances = 1000000;
  const Scene big = make_random_triangles(5000, 1);
  expect_error([&] { make_forest(big, p); }, {"5000000002 triangles", "32 bits"});
  Scene huge = mesh;
  std::vector<Vec3> pos;
  huge.frames->positions(0, pos);
  for (Vec3& v : pos) v = v * 2e9f;
  huge.frames = std::make_shared<StoredFrames>(std::vector<std::vector<Vec3>>{pos});
  p.instances = 100;
  p.frames = 1;
  expect_error([&] { make_forest(huge, p); }, {"forest: 100 instances", "beyond +-1e10"});
}

}  // namespace
}  // namespace atracer::test

namespace atracer::test {
namespace {

// From the command line: `info` counts the instances' triangles and says no
// soup is stored; `query` names each hit's instance (here the ground, 0,
// straight below the ray); `build` and `--structure-file`, which save and
// load one soup's structure, refuse a scene of instances alone and say why.
TEST(Forest, TheCommandLineCountsQueriesAndRefusesToSaveIt) {
  const std::string dir = temp_dir("forest_cli");
  {
    std::ofstream c(dir + "/c.json");
    c << R"({"scenes": {"tiny": {"generator": "random", "params": {"triangles": 60, "seed": 3}},
                        "f": {"generator": "forest", "params": {"mesh": "tiny", "instances": 30, "frames": 2, "seed": 5}}}})";
    std::ofstream r(dir + "/r.rays");
    r << "0 5 8 0 -1 0\n";  // beyond the copies (within +-7.2), over the ground (+-8.4)
  }
  const std::string bin = std::string(ATRACER_BINARY) + " ", scene = " --catalog " + dir + "/c.json -scn f";
  std::string out;
  ASSERT_EQ(run_command(bin + "info" + scene, &out), 0) << out;
  EXPECT_NE(out.find("triangles 1802\n"), std::string::npos) << out;
  EXPECT_NE(out.find("no soup is stored"), std::string::npos) << out;
  EXPECT_NE(out.find("instances 31 (1802 instanced triangles)"), std::string::npos) << out;
  ASSERT_EQ(run_command(bin + "query" + scene + " --rays " + dir + "/r.rays --hits " + dir + "/h.txt -q", &out), 0) << out;
  std::ifstream h(dir + "/h.txt");
  float t = 0, u = 0, v = 0;
  std::uint32_t prim = 0, instance = 7;
  ASSERT_TRUE(h >> t >> prim >> u >> v >> instance);
  EXPECT_NEAR(t, 5.0f, 1e-4f);
  EXPECT_LT(prim, 2u) << "a ground triangle";
  EXPECT_EQ(instance, 0u);
  EXPECT_EQ(run_command(bin + "build" + scene + " -o " + dir + "/s.ats", &out), 2) << out;
  EXPECT_NE(out.find("is a scene of instances alone (add --flatten"), std::string::npos) << out;
  ASSERT_EQ(run_command(bin + "build" + scene + " --flatten -o " + dir + "/s.ats -q", &out), 0) << out;
  EXPECT_EQ(run_command(bin + "query" + scene + " --structure-file " + dir + "/s.ats --rays " + dir + "/r.rays --hits " + dir + "/h2.txt", &out), 2)
      << out;
}

}  // namespace
}  // namespace atracer::test
