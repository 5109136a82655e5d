// libFuzzer target: the PLY loader (ASCII and binary).
#include "atracer/scene/ply_loader.h"
#include "atracer/util/error.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = atracer::fuzz::write_input("f.ply", data, size);
  try {
    const atracer::Scene s = atracer::load_ply(path);
    (void)s.triangle_count();
  } catch (const atracer::Error&) {
  }
  return 0;
}
