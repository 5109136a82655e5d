// libFuzzer target: atracer query's ray files, text and binary, with and
// without ray times (--shutter: a 7th or 9th number, ATRAYS2).
#include "atracer/app/query.h"
#include "atracer/util/error.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = atracer::fuzz::write_input("r.rays", data, size);
  for (atracer::RayFormat f : {atracer::RayFormat::Text, atracer::RayFormat::Binary})
    for (const bool timed : {false, true}) {
      try {
        std::vector<std::size_t> invalid;
        std::vector<float> times;
        const std::vector<atracer::Ray> rays = atracer::read_rays(path, f, invalid, timed ? &times : nullptr);
        if (!times.empty() && times.size() != rays.size()) __builtin_trap();  // one time a ray, or none
      } catch (const atracer::Error&) {
      }
    }
  return 0;
}
