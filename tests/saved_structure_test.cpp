// Saved structures (accel/serialize.h): every structure that can be saved
// gives the same hits after a save and load as after its build, on generated
// and real scenes, in both triangle-test modes, and after a refit; a
// truncated, corrupt or mismatched file is an Error and never a bad read.
#include <gtest/gtest.h>

#include <bit>
#include <cstring>

#include "atracer/accel/serialize.h"
#include "atracer/scene/catalog.h"
#include "atracer/scene/procedural.h"
#include "atracer/util/blob.h"
#include "atracer/util/rng.h"
#include "conformance.h"
#include "test_util.h"

namespace atracer::test {
namespace {

std::vector<std::string> saveable_structures() {
  std::vector<std::string> out;
  for (const auto& n : accel_names())
    if (make_accel(n)->supports_save()) out.push_back(n);
  return out;
}

/// Both structures answer every ray with the same bits (closest and any hit).
void expect_same_hits(const Accel& a, const Accel& b, const std::vector<Ray>& rays) {
  std::size_t differ = 0;
  for (const Ray& ray : rays) {
    Ray ra = ray, rb = ray;
    Hit ha, hb;
    const bool xa = a.intersect(ra, ha), xb = b.intersect(rb, hb);
    auto bits = [](float f) { return std::bit_cast<std::uint32_t>(f); };
    const bool same_hit = bits(ha.t) == bits(hb.t) && ha.prim == hb.prim && bits(ha.u) == bits(hb.u) && bits(ha.v) == bits(hb.v);
    const bool same = xa == xb && same_hit && a.occluded(ray) == b.occluded(ray);
    if (!same && differ++ == 0)
      ADD_FAILURE() << a.name() << ": first difference at ray (" << ray.org.x << "," << ray.org.y << "," << ray.org.z << ")";
  }
  EXPECT_EQ(differ, 0u) << a.name() << ": " << differ << " of " << rays.size() << " rays differ after a load";
}

/// Builds, saves, loads; checks the loaded copy against the built one and against brute force.
void check_round_trip(const std::string& name, const Scene& scene, bool watertight, unsigned ray_scale = 1) {
  SCOPED_TRACE(name + " on " + scene.name + (watertight ? " (watertight)" : ""));
  const FrameData data(scene, 0);
  BuildConfig config;
  config.watertight = watertight;
  auto built = make_accel(name);
  built->build(data.view(), config);
  const std::string bytes = save_structure(*built, data.view(), config);
  StructureFileInfo info;
  const auto loaded = load_structure(bytes, "test.ats", data.view(), &info);
  EXPECT_EQ(info.structure, name);
  EXPECT_EQ(info.triangles, data.view().triangle_count());
  EXPECT_EQ(info.config.watertight, watertight);
  EXPECT_EQ(loaded->name(), name);
  EXPECT_EQ(loaded->watertight(), watertight);
  EXPECT_EQ(loaded->node_count(), built->node_count());
  EXPECT_EQ(loaded->memory().total(), built->memory().total());
  EXPECT_EQ(loaded->describe(), built->describe());
  // Saving the loaded copy writes the same bytes.
  EXPECT_TRUE(save_structure(*loaded, data.view(), config) == bytes);
  const std::vector<Ray> rays = conformance_rays(data.view(), scene.camera, 41, ray_scale);
  expect_same_hits(*loaded, *built, rays);
  // brute is the reference itself: expect_same_hits has compared it already.
  if (name != "brute") {
    EXPECT_EQ(compare_with_reference(*loaded, data.view(), rays, brute_reference(data.view(), rays, watertight)), "");
  }
}

class SavedStructure : public ::testing::TestWithParam<std::string> {};

TEST_P(SavedStructure, LoadedGivesTheBuiltHitsOnGeneratedScenes) {
  for (const bool watertight : {false, true}) {
    check_round_trip(GetParam(), make_random_triangles(3000, 7), watertight);
    check_round_trip(GetParam(), make_closed_mesh("torus", 2), watertight);
  }
  // Tiny scenes: one triangle (a root leaf everywhere) and an empty scene.
  check_round_trip(GetParam(), make_random_triangles(1, 3), false);
  Scene empty = make_random_triangles(1, 3);
  empty.indices.clear();
  empty.material_ids.clear();
  const FrameData data(empty, 0);
  auto built = make_accel(GetParam());
  built->build(data.view(), BuildConfig{});
  const auto loaded = load_structure(save_structure(*built, data.view(), BuildConfig{}), "empty.ats", data.view());
  Ray r{{0, 0, -5}, 0.0f, {0, 0, 1}, kInfinity};
  Hit h;
  EXPECT_FALSE(loaded->intersect(r, h));
}

TEST_P(SavedStructure, LoadedGivesTheBuiltHitsOnTheSharedBunny) {
  ATRACER_REQUIRE_SHARED_SCENES();
  const Scene bunny = Catalog::builtin().load("bunny", shared_scenes());
  // brute traces 70k triangles per ray: the 2,500-ray set is enough there.
  check_round_trip(GetParam(), bunny, false, kSanitized || GetParam() == "brute" ? 1 : 2);
}

TEST_P(SavedStructure, ALoadedStructureRefitsLikeTheBuiltOne) {
  const Scene anim = make_explode(make_closed_mesh("icosphere", 3), 3, 5);
  const FrameData f0(anim, 0), f2(anim, 2);
  auto built = make_accel(GetParam());
  built->build(f0.view(), BuildConfig{});
  auto loaded = load_structure(save_structure(*built, f0.view(), BuildConfig{}), "anim.ats", f0.view());
  built->refit(f2.view());
  loaded->refit(f2.view());
  const std::vector<Ray> rays = conformance_rays(f2.view(), anim.camera, 43);
  expect_same_hits(*loaded, *built, rays);
  EXPECT_EQ(compare_with_reference(*loaded, f2.view(), rays, brute_reference(f2.view(), rays)), "");
  // The structure now matches frame 2, so its saved form is for frame 2 only.
  const std::string bytes = save_structure(*loaded, f2.view(), BuildConfig{});
  EXPECT_NO_THROW(load_structure(bytes, "f2.ats", f2.view()));
  expect_error([&] { load_structure(bytes, "f2.ats", f0.view()); }, {"f2.ats", "different scene"});
}

/// Random byte changes in the body, loaded past the checksum: each is an
/// Error or a structure that traces without a bad read (ASan watches).
TEST_P(SavedStructure, CorruptBodiesAreErrorsOrStillSafeToTrace) {
  const Scene scene = make_random_triangles(401, 11);  // not a multiple of any pack width: padding lanes
  const FrameData data(scene, 0);
  auto built = make_accel(GetParam());
  built->build(data.view(), BuildConfig{});
  const std::string bytes = save_structure(*built, data.view(), BuildConfig{});
  const std::string body = bytes.substr(kStructureHeaderBytes);
  const std::vector<Ray> rays = conformance_rays(data.view(), scene.camera, 47);
  Rng rng(1234);
  std::size_t rejected = 0;
  const std::size_t trials = sanitized_scale(600, 3);
  for (std::size_t trial = 0; trial < trials; ++trial) {
    std::string mutated = body;
    const int changes = 1 + static_cast<int>(rng.below(4));
    for (int k = 0; k < changes; ++k) {
      const std::size_t at = rng.below(static_cast<std::uint32_t>(mutated.size()));
      mutated[at] = static_cast<char>(trial % 3 == 0 ? 0xff : rng.below(256));
    }
    auto accel = make_accel(GetParam());
    try {
      BlobReader in(mutated, "mutated.ats");
      accel->load(in, BuildConfig{}, data.view());
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("mutated.ats"), std::string::npos) << e.what();
      ++rejected;
      continue;
    }
    for (std::size_t i = 0; i < rays.size(); i += 7) {
      Ray r = rays[i];
      Hit h;
      if (accel->intersect(r, h)) {
        EXPECT_LT(h.prim, data.view().triangle_count());
      }
      accel->occluded(rays[i]);
    }
    accel->refit(data.view());
  }
  // Node and index bytes are a good share of every body: many changes must be caught.
  if (GetParam() != "brute" && GetParam() != "bvh") {
    EXPECT_GT(rejected, trials / 20) << "only " << rejected << " of " << trials << " corrupt bodies were rejected";
  }
}

/// A header that claims the index leaf layout (flag bit 2) for a file written
/// in the copy layout: a structure that honours the layout loads the ids and
/// traces right; one that never keeps indices (sbvh, bvh8) refuses the file
/// rather than trace packs it did not load.
TEST_P(SavedStructure, AnIndexLayoutFlagIsHonouredOrAnError) {
  const Scene scene = make_random_triangles(301, 19);
  const FrameData data(scene, 0);
  auto built = make_accel(GetParam());
  built->build(data.view(), BuildConfig{});
  const std::string body = save_structure(*built, data.view(), BuildConfig{}).substr(kStructureHeaderBytes);
  BuildConfig index;
  index.leaf_layout = LeafLayout::index;
  auto accel = make_accel(GetParam());
  try {
    BlobReader in(body, "flag.ats");
    accel->load(in, index, data.view());
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("flag.ats"), std::string::npos) << e.what();
    EXPECT_TRUE(GetParam() == "sbvh" || GetParam() == "bvh8") << GetParam() << " refused: " << e.what();
    return;
  }
  EXPECT_FALSE(GetParam() == "sbvh" || GetParam() == "bvh8") << GetParam() << " loaded packs it keeps no ids for";
  const std::vector<Ray> rays = conformance_rays(data.view(), scene.camera, 53);
  EXPECT_EQ(compare_with_reference(*accel, data.view(), rays, brute_reference(data.view(), rays)), "");
}

TEST_P(SavedStructure, EveryTruncationIsAnError) {
  const Scene scene = make_random_triangles(200, 13);
  const FrameData data(scene, 0);
  auto built = make_accel(GetParam());
  built->build(data.view(), BuildConfig{});
  const std::string bytes = save_structure(*built, data.view(), BuildConfig{});
  for (std::size_t k = 0; k < 64; ++k) {
    const std::size_t len = bytes.size() * k / 64;
    expect_error([&] { load_structure(bytes.substr(0, len), "cut.ats", data.view()); }, {"cut.ats"});
  }
  expect_error([&] { load_structure(bytes + "x", "long.ats", data.view()); }, {"long.ats", "1 bytes after the end"});
}

INSTANTIATE_TEST_SUITE_P(All, SavedStructure, ::testing::ValuesIn(saveable_structures()), structure_param_name);

TEST(SavedStructureFile, EveryStructureButEmbreeCanBeSaved) {
  for (const auto& n : accel_names()) {
    const bool embree = n.rfind("embree", 0) == 0;
    EXPECT_EQ(make_accel(n)->supports_save(), !embree) << n;
  }
#ifdef ATRACER_HAVE_EMBREE
  const Scene scene = make_random_triangles(20, 1);
  const FrameData data(scene, 0);
  auto e = make_accel("embree");
  e->build(data.view(), BuildConfig{});
  expect_error([&] { save_structure(*e, data.view(), BuildConfig{}); }, {"embree", "cannot be saved", "#137"});
#endif
}

/// Each header field is checked, with a message that says what is wrong.
TEST(SavedStructureFile, MismatchedAndCorruptHeadersGetClearErrors) {
  const Scene scene = make_random_triangles(300, 17);
  const FrameData data(scene, 0);
  auto bvh = make_accel("sbvh");
  bvh->build(data.view(), BuildConfig{});
  const std::string good = save_structure(*bvh, data.view(), BuildConfig{});
  auto patched = [&](std::size_t offset, const void* v, std::size_t n) {
    std::string s = good;
    std::memcpy(s.data() + offset, v, n);
    return s;
  };
  auto load = [&](const std::string& s, const SceneView& view) { return load_structure(s, "s.ats", view); };
  expect_error([&] { load("hello", data.view()); }, {"s.ats", "not an atracer structure file"});
  expect_error([&] { load(patched(0, "XTRSTRUC", 8), data.view()); }, {"not an atracer structure file"});
  const std::uint32_t v3 = 3, w3 = 3, flags = 8;  // bits 1, 2 and 4 are watertight, index leaves, spatial splits
  expect_error([&] { load(patched(8, &v3, 4), data.view()); }, {"s.ats", "format version 3", "reads version 2"});
  expect_error([&] { load(patched(12, &w3, 4), data.view()); }, {"3-wide SIMD"});
  char name[16] = "octree";
  expect_error([&] { load(patched(16, name, 16), data.view()); }, {"cannot make", "unknown structure"});
  std::memset(name, 'a', 16);
  expect_error([&] { load(patched(16, name, 16), data.view()); }, {"corrupt", "not NUL-terminated"});
  expect_error([&] { load(patched(72, &flags, 4), data.view()); }, {"corrupt", "flags"});
  const std::uint32_t zero = 0;
  expect_error([&] { load(patched(56, &zero, 4), data.view()); }, {"corrupt", "bins"});
  // Another scene: different counts, then the same counts with one vertex moved.
  const Scene other = make_random_triangles(301, 17);
  const FrameData other_data(other, 0);
  expect_error([&] { load(good, other_data.view()); }, {"s.ats", "300 triangles", "this one has 301"});
  std::vector<Vec3> moved(data.view().positions.begin(), data.view().positions.end());
  moved[5].x += 1e-3f;
  SceneView moved_view = data.view();
  moved_view.positions = moved;
  expect_error([&] { load(good, moved_view); }, {"s.ats", "different scene"});
  std::vector<std::uint32_t> swapped(data.view().indices.begin(), data.view().indices.end());
  std::swap(swapped[0], swapped[1]);
  SceneView swapped_view = data.view();
  swapped_view.indices = swapped;
  expect_error([&] { load(good, swapped_view); }, {"different scene"});
  // A flipped body byte fails the checksum.
  std::string flipped = good;
  flipped[kStructureHeaderBytes + 40] ^= 0x10;
  expect_error([&] { load(flipped, data.view()); }, {"s.ats", "corrupt", "checksum"});
  EXPECT_NO_THROW(load(good, data.view()));
}

TEST(SavedStructureFile, FilesRoundTripThroughTheFileSystem) {
  const std::string dir = temp_dir("saved_structure");
  const Scene scene = make_random_triangles(500, 19);
  const FrameData data(scene, 0);
  auto kd = make_accel("kdtree");
  kd->build(data.view(), BuildConfig{});
  save_structure_file(dir + "/kd.ats", *kd, data.view(), BuildConfig{});
  const auto loaded = load_structure_file(dir + "/kd.ats", data.view());
  expect_same_hits(*loaded, *kd, conformance_rays(data.view(), scene.camera, 53));
  expect_error([&] { load_structure_file(dir + "/missing.ats", data.view()); }, {"missing.ats"});
  expect_error([&] { load_structure_file(dir, data.view()); }, {"folder"});
}

}  // namespace
}  // namespace atracer::test
