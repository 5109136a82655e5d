// atracer query: the binary end to end against brute force on 100,000 rays per
// shared scene, both file formats, and bad input.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <functional>
#include <sstream>

#include "atracer/app/query.h"
#include "atracer/scene/catalog.h"
#include "atracer/scene/instancing.h"
#include "atracer/util/parallel.h"
#include "atracer/util/rng.h"
#include "test_util.h"

namespace atracer::test {
namespace {

int run(const std::string& args, std::string* output = nullptr) {
  return run_command(std::string(ATRACER_BINARY) + " " + args, output);
}

/// Binary hits: "ATHITS1" (16 bytes a hit), or "ATHITS2" for a scene of
/// instances (20 bytes: then each hit's instance into `instances`).
std::vector<Hit> read_binary_hits(const std::string& path, std::vector<std::uint32_t>* instances = nullptr) {
  std::ifstream in(path, std::ios::binary);
  std::string d((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const bool with_instance = d.substr(0, 7) == "ATHITS2";
  EXPECT_EQ(d.substr(0, 7), instances ? "ATHITS2" : "ATHITS1");
  std::uint64_t n = 0;
  std::memcpy(&n, d.data() + 8, 8);
  const std::size_t stride = with_instance ? 20 : 16;
  EXPECT_EQ(d.size(), 16 + stride * n);
  std::vector<Hit> hits(n);
  if (instances) instances->assign(n, kInvalidId);
  for (std::size_t i = 0; i < n && d.size() >= 16 + stride * n; ++i) {
    std::memcpy(&hits[i].t, d.data() + 16 + stride * i, 4);
    std::memcpy(&hits[i].prim, d.data() + 20 + stride * i, 4);
    std::memcpy(&hits[i].u, d.data() + 24 + stride * i, 4);
    std::memcpy(&hits[i].v, d.data() + 28 + stride * i, 4);
    if (instances && with_instance) std::memcpy(&(*instances)[i], d.data() + 32 + stride * i, 4);
  }
  return hits;
}

/// Half random rays around the scene, half aimed at random points inside random triangles.
std::vector<Ray> random_rays(const SceneView& view, std::size_t n, std::uint64_t seed) {
  Rng rng(seed);
  const BBox box = view.bounds();
  const float diag = length(box.extent());
  std::vector<Ray> rays;
  for (std::size_t i = 0; i < n; ++i) {
    const Vec3 o{rng.uniform(box.lo.x - 0.3f * diag, box.hi.x + 0.3f * diag), rng.uniform(box.lo.y - 0.3f * diag, box.hi.y + 0.3f * diag),
                 rng.uniform(box.lo.z - 0.3f * diag, box.hi.z + 0.3f * diag)};
    Vec3 d;
    if (i % 2) {
      const Triangle t = view.triangle(rng.below(static_cast<std::uint32_t>(view.triangle_count())));
      float a = rng.uniform(), b = rng.uniform();
      if (a + b > 1) { a = 1 - a; b = 1 - b; }
      d = t.p0 + (t.p1 - t.p0) * a + (t.p2 - t.p0) * b - o;
    } else {
      d = {rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)};
    }
    rays.push_back({o, 0.0f, d, kInfinity});
  }
  return rays;
}

TEST(Query, AgreesWithBruteForceOn100000RaysPerSharedScene) {
  ATRACER_REQUIRE_SHARED_SCENES();
  const std::string dir = temp_dir("query_shared");
  // Every shared scene; under sanitizers four of them (loading the big OBJ
  // files twice, here and in the binary, takes minutes under TSan; the query
  // loop and its threads are the same for every scene).
  std::vector<const char*> names = {"wooddoll", "hand", "toasters", "bunny", "dragon", "armadillo", "horse", "sponza", "kitchen", "robots"};
  if (kSanitized) names = {"wooddoll", "hand", "bunny", "kitchen"};
  for (const char* name : names) {
    SCOPED_TRACE(name);
    const Scene s = Catalog::builtin().load(name, shared_scenes());
    const FrameData f(s, 0);
    // 100,000 rays; 1,000 under sanitizers (the brute-force reference, 10^10
    // triangle tests on the dragon, dominates and runs 20-50x slower there).
    const std::vector<Ray> rays = random_rays(f.view(), sanitized_scale(100000, 100), 17);
    write_rays(dir + "/rays.bin", RayFormat::Binary, rays);
    ASSERT_EQ(run(std::string("query -scn ") + name + " --scene-root " + shared_scenes() + " --structure sbvh -th 2 --binary --rays " +
                  dir + "/rays.bin --hits " + dir + "/hits.bin"), 0);
    // The kitchen and the robots know their objects: traced through two
    // levels (other roundings: t within 1e-4, and a ray in a thousand may
    // meet an edge otherwise), each hit naming its instance.
    std::vector<std::uint32_t> instances, owner(s.triangle_count(), kInvalidId);
    if (s.instancing) {
      const Instancing& inst = *s.instancing;
      for (std::size_t i = 0; i < inst.instances.size(); ++i)
        for (std::size_t k = 0; k < inst.meshes[inst.instances[i].mesh].triangle_count(); ++k)
          owner[inst.soup_of(static_cast<std::uint32_t>(inst.first_triangle[i] + k))] = static_cast<std::uint32_t>(i);
    }
    const float tol = s.instancing ? 1e-4f : 1e-5f;
    const std::vector<Hit> hits = read_binary_hits(dir + "/hits.bin", s.instancing ? &instances : nullptr);
    ASSERT_EQ(hits.size(), rays.size());
    auto brute = make_accel("brute");
    brute->build(f.view(), BuildConfig{});
    std::vector<Hit> ref(rays.size());
    parallel_for(rays.size() / 1000, 2, [&](std::size_t c, unsigned) {
      for (std::size_t i = c * 1000; i < (c + 1) * 1000; ++i) { Ray r = rays[i]; brute->intersect(r, ref[i]); }
    });
    std::size_t bad = 0, hit_count = 0;
    for (std::size_t i = 0; i < rays.size(); ++i) {
      hit_count += ref[i].valid();
      bool ok = hits[i].valid() == ref[i].valid();
      if (ok && ref[i].valid()) {
        ok = std::fabs(hits[i].t - ref[i].t) <= tol * ref[i].t;
        if (ok && hits[i].prim != ref[i].prim) {  // a tie: the reported triangle must be hit at that t
          const Triangle t = f.view().triangle(hits[i].prim);
          float tt, u, v;
          ok = intersect_triangle(rays[i].org, rays[i].dir, 0, kInfinity, t.p0, t.p1, t.p2, tt, u, v) && std::fabs(tt - ref[i].t) <= tol * ref[i].t;
        }
        if (s.instancing) {
          EXPECT_EQ(instances[i], owner[hits[i].prim]) << i;
        }
      } else if (s.instancing && ok) {
        EXPECT_EQ(instances[i], kInvalidId) << "a miss names no instance";
      }
      bad += ok ? 0 : 1;
    }
    EXPECT_LE(bad, s.instancing ? rays.size() / 1000 : 0u);
    EXPECT_GT(hit_count, rays.size() / 3) << "the ray set hits the scene";
  }
}

TEST(Query, TextFormatRoundTripsAndMatchesBinary) {
  const std::string dir = temp_dir("query_text");
  const Scene s = Catalog::builtin().load("random", "");
  const std::vector<Ray> rays = random_rays(FrameData(s, 0).view(), 2000, 3);
  write_rays(dir + "/r.txt", RayFormat::Text, rays);
  write_rays(dir + "/r.bin", RayFormat::Binary, rays);
  std::vector<std::size_t> invalid;
  const std::vector<Ray> back = read_rays(dir + "/r.txt", RayFormat::Text, invalid);
  ASSERT_EQ(back.size(), rays.size());
  for (std::size_t i = 0; i < rays.size(); ++i) EXPECT_EQ(back[i].dir, rays[i].dir) << "%.9g keeps every bit";
  ASSERT_EQ(run("query -scn random --rays " + dir + "/r.txt --hits " + dir + "/h.txt"), 0);
  ASSERT_EQ(run("query -scn random --binary --rays " + dir + "/r.bin --hits " + dir + "/h.bin"), 0);
  std::ifstream in(dir + "/h.txt");
  const std::vector<Hit> bin = read_binary_hits(dir + "/h.bin");
  std::size_t i = 0;
  for (std::string line; std::getline(in, line); ++i) {
    ASSERT_LT(i, bin.size());
    if (line == "miss") { EXPECT_FALSE(bin[i].valid()); continue; }
    std::istringstream ls(line);
    float t; std::uint32_t prim;
    ls >> t >> prim;
    EXPECT_EQ(t, bin[i].t);
    EXPECT_EQ(prim, bin[i].prim);
  }
  EXPECT_EQ(i, rays.size());
  // Any-hit answers agree with closest-hit answers.
  ASSERT_EQ(run("query -scn random --any --rays " + dir + "/r.txt --hits " + dir + "/a.txt"), 0);
  std::ifstream any(dir + "/a.txt");
  i = 0;
  for (std::string line; std::getline(any, line); ++i) EXPECT_EQ(line == "1", bin[i].valid()) << i;
}

/// `atracer build -o` then `query --structure-file`: the same hits as a query
/// that builds, for every structure that can be saved, on an animated scene's
/// later frame (--frame) in the watertight mode too.
TEST(Query, SavedStructureFilesAnswerLikeAFreshBuild) {
  const std::string dir = temp_dir("query_saved");
  const Scene s = Catalog::builtin().load("random", "");
  write_rays(dir + "/r.bin", RayFormat::Binary, random_rays(FrameData(s, 0).view(), 3000, 5));
  for (const std::string structure : {"brute", "bvh", "sbvh", "bvh8", "bih", "sbih", "sbih2", "kdtree"}) {
    for (const std::string mode : {"", " --watertight"}) {
      SCOPED_TRACE(structure + mode);
      const std::string common = "-scn marbles --animate explode:3 --frame 2";
      std::string out;
      ASSERT_EQ(run("build " + common + " --structure " + structure + mode + " -o " + dir + "/s.ats", &out), 0) << out;
      EXPECT_NE(out.find("wrote " + dir + "/s.ats"), std::string::npos) << out;
      ASSERT_EQ(run("query " + common + " --structure " + structure + mode + " --binary --rays " + dir + "/r.bin --hits " + dir + "/built.bin"), 0);
      ASSERT_EQ(run("query " + common + " --structure-file " + dir + "/s.ats --binary --rays " + dir + "/r.bin --hits " + dir + "/loaded.bin"), 0);
      EXPECT_TRUE(read_text(dir + "/built.bin") == read_text(dir + "/loaded.bin"));
      // Another frame is another scene.
      ASSERT_EQ(run("query -scn marbles --animate explode:3 --frame 1 --structure-file " + dir + "/s.ats --rays " + dir + "/r.bin --binary", &out), 1);
      EXPECT_NE(out.find("s.ats: built for a different scene"), std::string::npos) << out;
    }
  }
  std::string out;
#ifdef ATRACER_HAVE_EMBREE
  EXPECT_EQ(run("build -scn marbles --structure embree -o " + dir + "/e.ats", &out), 1);
  EXPECT_NE(out.find("cannot be saved"), std::string::npos) << out;
  EXPECT_FALSE(std::filesystem::exists(dir + "/e.ats"));
#endif
  EXPECT_EQ(run("build -scn marbles", &out), 2);
  EXPECT_NE(out.find("build needs -o FILE"), std::string::npos) << out;
  EXPECT_EQ(run("build -scn marbles --frames 1:2 --frame 1 -o " + dir + "/f.ats", &out), 2);
  EXPECT_NE(out.find("both pick frames"), std::string::npos) << out;
  // -o naming a scene file (here another frame of an OBJ sequence) replaces nothing.
  write_text(dir + "/frame_00.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
  write_text(dir + "/frame_01.obj", "v 0 0 0\nv 1 0 0\nv 0 1 1\nf 1 2 3\n");
  EXPECT_EQ(run("build --scene '" + dir + "/frame_%02d.obj' -o " + dir + "/frame_01.obj", &out), 1);
  EXPECT_NE(out.find("frame_01.obj: exists and is not an atracer structure file"), std::string::npos) << out;
  EXPECT_EQ(read_text(dir + "/frame_01.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 1\nf 1 2 3\n");
  // An older structure file is replaced.
  ASSERT_EQ(run("build -scn marbles --structure bih -o " + dir + "/s.ats", &out), 0) << out;
  EXPECT_EQ(run("query -scn marbles --rays " + dir + "/r.bin --binary --structure-file " + dir + "/s.ats -bn 16", &out), 2);
  EXPECT_NE(out.find("does not apply with --structure-file"), std::string::npos) << out;
  EXPECT_EQ(run("render -scn marbles -o " + dir + "/x.ats", &out), 2);
  EXPECT_NE(out.find("belongs to 'atracer build'"), std::string::npos) << out;
  EXPECT_EQ(run("query -scn marbles --rays " + dir + "/r.bin --binary --structure-file " + dir + "/r.bin", &out), 1);
  EXPECT_NE(out.find("not an atracer structure file"), std::string::npos) << out;
}

TEST(Query, BadInputGetsAClearErrorOrADocumentedMiss) {
  const std::string dir = temp_dir("query_bad");
  std::string out;
  write_text(dir + "/short.txt", "0 0 0 1 0 0\n0 0 0 1 0\n");
  EXPECT_EQ(run("query -scn random --rays " + dir + "/short.txt", &out), 1);
  EXPECT_NE(out.find("short.txt:2: expected 6 numbers"), std::string::npos) << out;
  write_text(dir + "/word.txt", "0 0 zero 1 0 0\n");
  EXPECT_EQ(run("query -scn random --rays " + dir + "/word.txt", &out), 1);
  EXPECT_NE(out.find("word.txt:1: 'zero' is not a number"), std::string::npos) << out;
  write_text(dir + "/bad.bin", "ATRAYS1");
  EXPECT_EQ(run("query -scn random --binary --rays " + dir + "/bad.bin", &out), 1);
  EXPECT_NE(out.find("not a binary ray file"), std::string::npos) << out;
  std::string big("ATRAYS1\0", 8);
  const std::uint64_t n = 1000000;
  big.append(reinterpret_cast<const char*>(&n), 8);
  write_text(dir + "/big.bin", big);
  EXPECT_EQ(run("query -scn random --binary --rays " + dir + "/big.bin", &out), 1);
  EXPECT_NE(out.find("larger than the file holds"), std::string::npos) << out;
  EXPECT_EQ(run("query -scn random --rays /nonexistent/rays.txt", &out), 1);
  EXPECT_NE(out.find("/nonexistent/rays.txt: cannot open file"), std::string::npos) << out;
  EXPECT_EQ(run("query -scn random", &out), 2) << "no --rays";
  // NaN and zero-length directions, and tmin > tmax: documented misses with a warning.
  write_text(dir + "/odd.txt", "0.5 0.5 -1 0 0 1\n0.5 0.5 -1 nan 0 1\n0.5 0.5 -1 0 0 0\n0.5 0.5 -1 0 0 1 5 1\n");
  EXPECT_EQ(run("query -scn random --rays " + dir + "/odd.txt --hits " + dir + "/odd.hits", &out), 0) << out;
  EXPECT_NE(out.find("3 ray(s) cannot be traced"), std::string::npos) << out;
  std::ifstream in(dir + "/odd.hits");
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  ASSERT_EQ(lines.size(), 4u);
  EXPECT_EQ(lines[1], "miss");
  EXPECT_EQ(lines[2], "miss");
  EXPECT_EQ(lines[3], "miss");
}

}  // namespace
}  // namespace atracer::test
