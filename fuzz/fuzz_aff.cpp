// libFuzzer target: the BART AFF loader, and evaluation of its first and last frames.
#include "atracer/scene/aff_loader.h"
#include "atracer/util/error.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = atracer::fuzz::write_input("f.aff", data, size);
  try {
    const atracer::Scene s = atracer::load_aff(path);
    std::vector<atracer::Vec3> p;
    s.frames->positions(0, p);
    s.frames->positions(s.frame_count() - 1, p);
  } catch (const atracer::Error&) {
  }
  return 0;
}
