// libFuzzer target: the BART AFF loader, and evaluation of its first and last
// frames: positions, normals (patches, tpa keys, tessellated s and c) and
// FrameData's checks, with a small tessellation so inputs stay cheap.
#include "atracer/scene/aff_loader.h"
#include "atracer/util/error.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = atracer::fuzz::write_input("f.aff", data, size);
  try {
    atracer::AffOptions options;
    options.tessellation = 5;
    const atracer::Scene s = atracer::load_aff(path, options);
    std::vector<atracer::Vec3> p;
    s.frames->positions(0, p);
    s.frames->normals(0, p);
    const atracer::FrameData last(s, s.frame_count() - 1);
    (void)last.view();
  } catch (const atracer::Error&) {
  }
  return 0;
}
