// libFuzzer target: atracer query's ray files, text and binary.
#include "atracer/app/query.h"
#include "atracer/util/error.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = atracer::fuzz::write_input("r.rays", data, size);
  for (atracer::RayFormat f : {atracer::RayFormat::Text, atracer::RayFormat::Binary}) {
    try {
      std::vector<std::size_t> invalid;
      (void)atracer::read_rays(path, f, invalid);
    } catch (const atracer::Error&) {
    }
  }
  return 0;
}
