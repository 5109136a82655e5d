// libFuzzer target: saved structure files (accel/serialize.h). Input byte 0
// picks the mode. Below 128: the rest is a whole file, loaded for a fixed
// 64-triangle scene (header, scene hash, checksum and body checks). From 128:
// the rest after byte 1 is a body handed straight to one structure's load()
// (byte 0 picks it, bit 0 of byte 1 the watertight flag), past the checksum,
// so the fuzzer works on the index and tree checks. A structure that loads is
// then traced and refitted; a hit on a triangle the scene lacks is a finding.
// With $ATRACER_FUZZ_SEEDS_DIR set, writes one seed per structure and mode there
// first (scripts/fuzz.sh does), so the seeds always match the current format.
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "atracer/accel/serialize.h"
#include "atracer/scene/procedural.h"
#include "atracer/util/blob.h"
#include "atracer/util/error.h"
#include "fuzz_common.h"

namespace {

using namespace atracer;

struct Fixture {
  Scene scene = make_random_triangles(64, 1);
  FrameData data{scene, 0};
  std::vector<std::string> structures;
  std::vector<Ray> rays;
  Fixture() {
    for (const auto& n : accel_names())
      if (make_accel(n)->supports_save()) structures.push_back(n);
    const BBox b = data.view().bounds();
    for (int i = 0; i < 64; ++i) {
      const float f = static_cast<float>(i) / 64.0f;
      const Vec3 o{b.lo.x + f * (b.hi.x - b.lo.x), b.hi.y + 1.0f, b.lo.z + (1 - f) * (b.hi.z - b.lo.z)};
      rays.push_back({o, 0.0f, b.center() - o + Vec3{0.1f * f, 0, -0.1f * f}, kInfinity});
    }
  }
};

const Fixture& fixture() {
  static const Fixture f;
  return f;
}

void trace(const Accel& accel, const Fixture& f) {
  for (const Ray& ray : f.rays) {
    Ray r = ray;
    Hit h;
    if (accel.intersect(r, h) && h.prim >= f.data.view().triangle_count()) __builtin_trap();
    (void)accel.occluded(ray);
  }
}

void write_seed(const std::string& dir, const std::string& name, char mode0, char mode1, const std::string& bytes, bool body) {
  std::ofstream out(dir + "/" + name, std::ios::binary);
  out.put(mode0);
  if (body) out.put(mode1);
  out << bytes;
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  const char* dir = std::getenv("ATRACER_FUZZ_SEEDS_DIR");
  if (!dir) return 0;
  const Fixture& f = fixture();
  std::filesystem::create_directories(dir);
  for (std::size_t k = 0; k < f.structures.size(); ++k)
    for (const bool watertight : {false, true}) {
      BuildConfig config;
      config.watertight = watertight;
      config.max_leaf = 4;
      auto accel = make_accel(f.structures[k]);
      accel->build(f.data.view(), config);
      const std::string file = save_structure(*accel, f.data.view(), config);
      const std::string tag = f.structures[k] + (watertight ? "-watertight" : "");
      write_seed(dir, "file-" + tag, 0, 0, file, false);
      write_seed(dir, "body-" + tag, static_cast<char>(128 + k), watertight ? 1 : 0, file.substr(kStructureHeaderBytes), true);
    }
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < 1) return 0;
  const Fixture& f = fixture();
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  std::unique_ptr<Accel> accel;
  try {
    if (data[0] < 128) {
      accel = load_structure(bytes.substr(1), "f.ats", f.data.view());
    } else {
      if (size < 2) return 0;
      accel = make_accel(f.structures[(data[0] - 128u) % f.structures.size()]);
      BuildConfig config;
      config.watertight = (data[1] & 1u) != 0;
      BlobReader in(bytes.substr(2), "f.ats");
      accel->load(in, config, f.data.view());
    }
  } catch (const Error&) {
    return 0;
  }
  trace(*accel, f);
  try {
    accel->refit(f.data.view());
  } catch (const Error&) {
    return 0;  // only the kd-tree rebuilds, and its settings are checked
  }
  trace(*accel, f);
  return 0;
}
