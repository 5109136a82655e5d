#include "atracer/scene/gltf_accessors.h"

#include <tiny_gltf.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "atracer/util/error.h"
#include "atracer/util/memory.h"

namespace atracer::gltf {
namespace {

std::string at(const char* array, int index) { return std::string(array) + "[" + std::to_string(index) + "]"; }

/// Bytes of one component of a glTF component type, or 0 for an unknown one.
std::size_t component_bytes(int type) {
  switch (type) {
    case TINYGLTF_COMPONENT_TYPE_BYTE:
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE: return 1;
    case TINYGLTF_COMPONENT_TYPE_SHORT:
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: return 2;
    case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT:
    case TINYGLTF_COMPONENT_TYPE_FLOAT: return 4;
    default: return 0;
  }
}

template <class T>
T load(const unsigned char* p) {
  T v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

}  // namespace

void Accessors::fail(const std::string& path, const std::string& message) const { throw Error(file_ + ": " + path + ": " + message); }

std::size_t Accessors::count(int index, const std::string& what) const {
  if (index < 0 || static_cast<std::size_t>(index) >= model_.accessors.size())
    fail(what, "accessor " + std::to_string(index) + " does not exist (the file has " + std::to_string(model_.accessors.size()) + ")");
  return model_.accessors[static_cast<std::size_t>(index)].count;
}

std::span<const unsigned char> Accessors::view_bytes(int view, const std::string& what) const {
  if (view < 0 || static_cast<std::size_t>(view) >= model_.bufferViews.size())
    fail(what, "buffer view " + std::to_string(view) + " does not exist");
  const tinygltf::BufferView& v = model_.bufferViews[static_cast<std::size_t>(view)];
  const std::string vpath = at("bufferViews", view);
  if (v.buffer < 0 || static_cast<std::size_t>(v.buffer) >= model_.buffers.size())
    fail(vpath + ".buffer", "buffer " + std::to_string(v.buffer) + " does not exist");
  const std::vector<unsigned char>& data = model_.buffers[static_cast<std::size_t>(v.buffer)].data;
  if (v.byteOffset > data.size() || v.byteLength > data.size() - v.byteOffset)
    fail(vpath + ".byteLength", "bytes " + std::to_string(v.byteOffset) + " + " + std::to_string(v.byteLength) + " lie beyond buffer " +
                                    std::to_string(v.buffer) + "'s " + std::to_string(data.size()));
  return {data.data() + v.byteOffset, v.byteLength};
}

Accessors::Elements Accessors::elements(int index, int components, const std::string& what) const {
  count(index, what);
  const tinygltf::Accessor& a = model_.accessors[static_cast<std::size_t>(index)];
  const std::string path = at("accessors", index);
  const int want = components == 1 ? TINYGLTF_TYPE_SCALAR : components == 2 ? TINYGLTF_TYPE_VEC2 : components == 3 ? TINYGLTF_TYPE_VEC3
                 : components == 4 ? TINYGLTF_TYPE_VEC4 : components == 16 ? TINYGLTF_TYPE_MAT4 : -1;
  if (a.type != want) fail(path + ".type", "expected " + std::to_string(components) + " components an element (not a matrix of padded columns) for " + what);
  const std::size_t cb = component_bytes(a.componentType);
  if (cb == 0) fail(path + ".componentType", "unknown component type " + std::to_string(a.componentType));
  Elements e;
  e.component_type = a.componentType;
  e.normalized = a.normalized;
  e.count = a.count;
  if (a.normalized && (a.componentType == TINYGLTF_COMPONENT_TYPE_FLOAT || a.componentType == TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT))
    fail(path + ".normalized", "only byte and short components are normalized");
  if (a.bufferView < -1) fail(path + ".bufferView", "buffer view " + std::to_string(a.bufferView) + " does not exist");
  const std::size_t element = cb * static_cast<std::size_t>(components);
  // The count is bounded by the bytes behind it, but for an accessor of no
  // buffer view (zeros, or sparse alone): checked before it is allocated.
  if (a.count == 0) fail(path + ".count", "must be at least 1");
  // A buffer-less accessor's zeros are bounded by the file's own bytes (64
  // MiB beside them): a few hundred bytes of JSON may not ask for gigabytes.
  if (a.bufferView < 0) {
    std::size_t buffers = 0;
    for (const tinygltf::Buffer& b : model_.buffers) buffers += b.data.size();
    if (a.count > ((std::size_t{64} << 20) + 8 * buffers) / element)
      fail(path + ".count", std::to_string(a.count) + " elements are more than any buffer holds");
  }
  // Everything decoded so far, as floats, with the copies the loader makes
  // of it: one accessor used by many primitives or channels adds up.
  decoded_ += a.count * static_cast<std::size_t>(components) * 4;
  require_memory(3 * decoded_, "the accessors read so far", file_ + ": " + path);
  std::vector<unsigned char>& out = e.owned;
  if (a.bufferView >= 0) {
    const std::span<const unsigned char> bytes = view_bytes(a.bufferView, path + ".bufferView");
    const tinygltf::BufferView& v = model_.bufferViews[static_cast<std::size_t>(a.bufferView)];
    const std::string vpath = at("bufferViews", a.bufferView);
    const std::size_t stride = v.byteStride ? v.byteStride : element;
    if (v.byteStride && (v.byteStride < element || v.byteStride > 252 || v.byteStride % 4 != 0))
      fail(vpath + ".byteStride", std::to_string(v.byteStride) + " is not a multiple of 4 in [" + std::to_string(element) + ", 252]");
    if (a.byteOffset > v.byteLength || a.count - 1 > (v.byteLength - a.byteOffset - std::min(element, v.byteLength - a.byteOffset)) / stride ||
        element > v.byteLength - a.byteOffset)
      fail(path + ".count", std::to_string(a.count) + " elements of " + std::to_string(element) + " bytes from byte " +
                                std::to_string(a.byteOffset) + " lie beyond buffer view " + std::to_string(a.bufferView) + "'s " +
                                std::to_string(v.byteLength) + " bytes");
    e.base = bytes.data() + a.byteOffset;
    e.stride = stride;
    if (a.sparse.isSparse) {  // substituted in a copy
      out.resize(a.count * element);
      for (std::size_t i = 0; i < a.count; ++i) std::memcpy(out.data() + i * element, e.base + i * stride, element);
    }
  } else {
    out.assign(a.count * element, 0);
  }
  if (!out.empty()) {
    e.base = out.data();
    e.stride = element;
  }
  if (a.sparse.isSparse) {
    const std::string sp = path + ".sparse";
    if (a.sparse.count <= 0 || static_cast<std::size_t>(a.sparse.count) > a.count)
      fail(sp + ".count", std::to_string(a.sparse.count) + " substitutions for " + std::to_string(a.count) + " elements");
    const auto n = static_cast<std::size_t>(a.sparse.count);
    // `bytes` from `offset` of buffer view `view` (each checked).
    auto view_range = [&](int view, int offset, std::size_t bytes, const std::string& p) {
      const std::span<const unsigned char> all = view_bytes(view, p + ".bufferView");
      if (offset < 0 || static_cast<std::size_t>(offset) > all.size() || bytes > all.size() - static_cast<std::size_t>(offset))
        fail(p + ".byteOffset", std::to_string(bytes) + " bytes lie beyond buffer view " + std::to_string(view));
      return all.data() + offset;
    };
    const std::size_t ib = component_bytes(a.sparse.indices.componentType);
    if (ib == 0 || a.sparse.indices.componentType == TINYGLTF_COMPONENT_TYPE_BYTE || a.sparse.indices.componentType == TINYGLTF_COMPONENT_TYPE_SHORT ||
        a.sparse.indices.componentType == TINYGLTF_COMPONENT_TYPE_FLOAT)
      fail(sp + ".indices.componentType", "expected an unsigned integer type");
    const unsigned char* idx = view_range(a.sparse.indices.bufferView, a.sparse.indices.byteOffset, n * ib, sp + ".indices");
    const unsigned char* val = view_range(a.sparse.values.bufferView, a.sparse.values.byteOffset, n * element, sp + ".values");
    std::size_t last = 0;
    for (std::size_t k = 0; k < n; ++k) {
      const std::size_t i = ib == 1 ? idx[k] : ib == 2 ? load<std::uint16_t>(idx + 2 * k) : load<std::uint32_t>(idx + 4 * k);
      if (i >= a.count || (k > 0 && i <= last))
        fail(sp + ".indices", "index " + std::to_string(i) + " (substitution " + std::to_string(k) + ") is not an increasing element below " +
                                  std::to_string(a.count));
      last = i;
      std::memcpy(out.data() + i * element, val + k * element, element);
    }
  }
  return e;
}

std::vector<float> Accessors::floats(int index, int components, const std::string& what) const {
  const Elements e = elements(index, components, what);
  const int type = e.component_type;
  const bool normalized = e.normalized;
  const std::size_t cb = std::max<std::size_t>(component_bytes(type), 1), per = static_cast<std::size_t>(components);  // elements() checked the type
  const std::size_t n = e.count * per;
  std::vector<float> out(n);
  if (type == TINYGLTF_COMPONENT_TYPE_FLOAT) {  // the common case: copied a whole element at a time, then checked
    for (std::size_t i = 0; i < e.count; ++i) std::memcpy(out.data() + i * per, e.base + i * e.stride, 4 * per);
    for (std::size_t i = 0; i < n; ++i)
      if (!std::isfinite(out[i])) fail(at("accessors", index), "element " + std::to_string(i / per) + " is not finite (" + what + ")");
    return out;
  }
  for (std::size_t i = 0; i < n; ++i) {
    const unsigned char* p = e.base + (i / per) * e.stride + (i % per) * cb;
    float f = 0;
    switch (type) {
      case TINYGLTF_COMPONENT_TYPE_FLOAT: f = load<float>(p); break;
      case TINYGLTF_COMPONENT_TYPE_BYTE: f = normalized ? std::max(static_cast<float>(load<std::int8_t>(p)) / 127.0f, -1.0f) : load<std::int8_t>(p); break;
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE: f = normalized ? static_cast<float>(p[0]) / 255.0f : p[0]; break;
      case TINYGLTF_COMPONENT_TYPE_SHORT:
        f = normalized ? std::max(static_cast<float>(load<std::int16_t>(p)) / 32767.0f, -1.0f) : load<std::int16_t>(p);
        break;
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: f = normalized ? static_cast<float>(load<std::uint16_t>(p)) / 65535.0f : load<std::uint16_t>(p); break;
      default: f = static_cast<float>(load<std::uint32_t>(p)); break;  // UNSIGNED_INT (not a float attribute type, but exact below 2^24)
    }
    if (!std::isfinite(f)) fail(at("accessors", index), "element " + std::to_string(i / static_cast<std::size_t>(components)) + " is not finite (" + what + ")");
    out[i] = f;
  }
  return out;
}

std::vector<std::uint32_t> Accessors::integers(int index, int components, const std::string& what) const {
  const Elements e = elements(index, components, what);
  const int type = e.component_type;
  if (type != TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE && type != TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT && type != TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT)
    fail(at("accessors", index) + ".componentType", "expected an unsigned integer type for " + what);
  const std::size_t cb = std::max<std::size_t>(component_bytes(type), 1), per = static_cast<std::size_t>(components);  // elements() checked the type
  std::vector<std::uint32_t> out(e.count * per);
  for (std::size_t i = 0; i < e.count; ++i) {
    const unsigned char* el = e.base + i * e.stride;
    for (std::size_t c = 0; c < per; ++c) {
      const unsigned char* p = el + c * cb;
      out[i * per + c] = cb == 1 ? p[0] : cb == 2 ? load<std::uint16_t>(p) : load<std::uint32_t>(p);
    }
  }
  return out;
}

}  // namespace atracer::gltf
