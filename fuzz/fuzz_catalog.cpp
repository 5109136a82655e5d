// libFuzzer target: the scene catalog parser.
#include "atracer/scene/catalog.h"
#include "atracer/util/error.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  try {
    const atracer::Catalog c = atracer::Catalog::parse(std::string(reinterpret_cast<const char*>(data), size), "fuzz");
    (void)c.names();
  } catch (const atracer::Error&) {
  }
  return 0;
}
