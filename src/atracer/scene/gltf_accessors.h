#pragma once
/// \file glTF 2.0 accessors read with every check (issue 45): an accessor's
/// elements from its buffer view (byteStride, normalized integers, sparse
/// substitutions), each error naming the file and the JSON path of the
/// value that is wrong ("accessors[3].count: ..."). tinygltf parses the
/// JSON and decodes base64; it leaves the bounds to its caller.
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace tinygltf {
class Model;
}

namespace atracer::gltf {

class Accessors {
 public:
  Accessors(const tinygltf::Model& model, std::string file) : model_(model), file_(std::move(file)) {}
  /// Accessor `index` as `components` floats an element (SCALAR 1, VEC2 2,
  /// VEC3 3, VEC4 4, MAT4 16): FLOAT as is; integers normalized as the spec
  /// says where the accessor is, else converted (KHR_mesh_quantization).
  /// `what` names the accessor's user in errors ("meshes[0].primitives[1].attributes.POSITION").
  std::vector<float> floats(int index, int components, const std::string& what) const;
  /// Accessor `index` as unsigned integers (indices, joints): UNSIGNED_BYTE,
  /// UNSIGNED_SHORT or UNSIGNED_INT SCALARs (`components` 1) or VECn.
  std::vector<std::uint32_t> integers(int index, int components, const std::string& what) const;
  /// The element count of accessor `index` (checked to exist).
  std::size_t count(int index, const std::string& what) const;
  /// Throws Error("FILE: PATH: message").
  [[noreturn]] void fail(const std::string& path, const std::string& message) const;
  const std::string& file() const { return file_; }
  /// Buffer view `view`'s bytes, checked to exist and to lie within its buffer (`what` names the reference).
  std::span<const unsigned char> view_bytes(int view, const std::string& what) const;

 private:
  /// An accessor's raw elements after its checks: element i at base + i x
  /// stride, in the buffer itself, or in `owned` where the accessor is
  /// sparse or has no buffer view (zeros, then the substitutions).
  struct Elements {
    const unsigned char* base = nullptr;
    std::size_t stride = 0, count = 0;
    int component_type = 0;
    bool normalized = false;
    std::vector<unsigned char> owned;
  };
  Elements elements(int index, int components, const std::string& what) const;
  const tinygltf::Model& model_;
  std::string file_;
  mutable std::uint64_t decoded_ = 0;  ///< Bytes of floats the accessors read so far came to.
};

}  // namespace atracer::gltf
