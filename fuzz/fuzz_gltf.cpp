// libFuzzer target: the glTF loader (.gltf JSON and .glb), from memory,
// reading no external file (buffers must be data: URIs or the GLB chunk).
#include "atracer/scene/gltf_loader.h"
#include "atracer/scene/instanced_frame.h"
#include "atracer/util/error.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  try {
    atracer::GltfOptions options;
    options.external_files = false;
    const atracer::Scene s = atracer::load_gltf_bytes(std::string(reinterpret_cast<const char*>(data), size), "f.gltf", "", options);
    // Its first and last frames as a renderer loads them.
    atracer::FrameData first(s, 0), last(s, s.frame_count() - 1);
    (void)first.view().bounds();
    (void)last.view().world_triangle_count();
  } catch (const atracer::Error&) {
  }
  return 0;
}
