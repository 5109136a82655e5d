// libFuzzer target: the OBJ loader (with an MTL beside it: the input's second half).
#include "atracer/scene/obj_loader.h"
#include "atracer/util/error.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::size_t half = size / 2;
  atracer::fuzz::write_input("m.mtl", data + half, size - half);
  const std::string path = atracer::fuzz::write_input("f.obj", data, size);
  try {
    const atracer::Scene s = atracer::load_obj_sequence({path});
    (void)s.triangle_count();
  } catch (const atracer::Error&) {
  }
  return 0;
}
