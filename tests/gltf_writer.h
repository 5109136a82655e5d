#pragma once
// A small glTF writer for the tests (issue 45): a JSON document (nlohmann)
// with one buffer, written as .gltf with an external .bin, or as .glb.
#include <cstddef>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace atracer::test {

/// A glTF document with one external buffer, written by the test.
struct GltfFile {
  nlohmann::json doc = {{"asset", {{"version", "2.0"}}}, {"buffers", nlohmann::json::array()}, {"bufferViews", nlohmann::json::array()}, {"accessors", nlohmann::json::array()}};
  std::string bin;
  /// Appends bytes as a buffer view (byteStride `stride`, 0 none); returns its index.
  int view(const void* data, std::size_t bytes, std::size_t stride = 0) {
    while (bin.size() % 4) bin.push_back('\0');
    nlohmann::json v = {{"buffer", 0}, {"byteOffset", bin.size()}, {"byteLength", bytes}};
    if (stride) v["byteStride"] = stride;
    bin.append(static_cast<const char*>(data), bytes);
    doc["bufferViews"].push_back(v);
    return static_cast<int>(doc["bufferViews"].size() - 1);
  }
  int accessor(int view, int component, std::size_t count, const char* type, std::size_t offset = 0) {
    doc["accessors"].push_back({{"bufferView", view}, {"componentType", component}, {"count", count}, {"type", type}, {"byteOffset", offset}});
    return static_cast<int>(doc["accessors"].size() - 1);
  }
  int floats(const std::vector<float>& v, const char* type, std::size_t per) {
    return accessor(view(v.data(), v.size() * 4), 5126, v.size() / per, type);
  }
  std::string write(const std::string& dir, const std::string& name) {
    std::ofstream(dir + "/" + name + ".bin", std::ios::binary) << bin;
    doc["buffers"] = nlohmann::json::array({{{"uri", name + ".bin"}, {"byteLength", bin.size()}}});
    std::string path = dir + "/" + name + ".gltf";
    std::ofstream(path) << doc.dump();
    return path;
  }
  /// The same as one binary .glb: the JSON chunk, then the buffer as the BIN chunk.
  std::string write_glb(const std::string& dir, const std::string& name) {
    nlohmann::json d = doc;
    d["buffers"] = nlohmann::json::array({{{"byteLength", bin.size()}}});
    std::string js = d.dump(), body = bin;
    while (js.size() % 4) js.push_back(' ');
    while (body.size() % 4) body.push_back('\0');
    auto u32 = [](std::size_t v) {
      std::string s(4, '\0');
      for (int k = 0; k < 4; ++k) s[static_cast<std::size_t>(k)] = static_cast<char>((v >> (8 * k)) & 0xff);
      return s;
    };
    std::string path = dir + "/" + name + ".glb";
    std::ofstream(path, std::ios::binary) << "glTF" << u32(2) << u32(12 + 8 + js.size() + 8 + body.size()) << u32(js.size()) << "JSON" << js
                                          << u32(body.size()) << std::string("BIN\0", 4) << body;
    return path;
  }
};

}  // namespace atracer::test
