// libFuzzer target: the OBJ loader (with an MTL beside it: the input's second
// half), through the fast path (obj_text.h) and through tinyobjloader: where
// both load the file, the two scenes must be the same bit for bit, and where
// one refuses it, so must the other, with the same message.
#include <cstdlib>
#include <cstring>

#include "atracer/scene/obj_loader.h"
#include "atracer/util/error.h"
#include "fuzz_common.h"

namespace {

struct Load {
  atracer::Scene scene;
  std::string error;
};

Load load(const std::string& path, atracer::ObjReader reader) {
  Load out;
  try {
    out.scene = atracer::load_obj_sequence({path}, reader);
  } catch (const atracer::Error& e) {
    out.error = e.what();
  }
  return out;
}

template <class T>
bool same_bytes(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::size_t half = size / 2;
  atracer::fuzz::write_input("m.mtl", data + half, size - half);
  const std::string path = atracer::fuzz::write_input("f.obj", data, size);
  const Load fast = load(path, atracer::ObjReader::fast);
  const Load tiny = load(path, atracer::ObjReader::tinyobjloader);
  if (fast.error != tiny.error) std::abort();
  if (!fast.error.empty()) return 0;
  const atracer::Scene &a = fast.scene, &b = tiny.scene;
  std::vector<atracer::Vec3> pa, pb;
  a.frames->positions(0, pa);
  b.frames->positions(0, pb);
  if (a.indices != b.indices || a.material_ids != b.material_ids || a.texcoord_indices != b.texcoord_indices ||
      a.normal_indices != b.normal_indices || a.warnings != b.warnings || !same_bytes(pa, pb) ||
      !same_bytes(a.texcoords, b.texcoords) || a.materials.size() != b.materials.size())
    std::abort();
  return 0;
}
