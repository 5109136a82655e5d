#include "atracer/accel/serialize.h"

#include <algorithm>
#include <array>
#include <cstdio>
#include <bit>
#include <cstring>
#include <fstream>

#include "atracer/simd/simd.h"
#include "atracer/util/blob.h"
#include "atracer/util/file_io.h"
#include "atracer/util/parse.h"
#include <xxhash.h>

namespace atracer {
namespace {

constexpr char kMagic[8] = {'A', 'T', 'R', 'S', 'T', 'R', 'U', 'C'};
constexpr std::size_t kNameBytes = 16;
static_assert(std::endian::native == std::endian::little, "the structure format is little-endian");

/// XXH3-64 of the header's first 88 bytes and then the body: every byte but the checksum's own.
std::uint64_t file_checksum(std::string_view header88, std::string_view body) {
  XXH3_state_t* state = XXH3_createState();
  ATRACER_CHECK(state != nullptr, "out of memory for the checksum state");
  XXH3_64bits_reset(state);
  XXH3_64bits_update(state, header88.data(), kStructureHeaderBytes - 8);
  XXH3_64bits_update(state, body.data(), body.size());
  const std::uint64_t h = XXH3_64bits_digest(state);
  XXH3_freeState(state);
  return h;
}

std::string hex(std::uint64_t v) {
  char buf[24];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(v));
  return buf;
}

}  // namespace

std::uint64_t scene_hash(const SceneView& view) {
  const XXH64_hash_t topology = XXH3_64bits(view.indices.data(), view.indices.size_bytes());
  return XXH3_64bits_withSeed(view.positions.data(), view.positions.size_bytes(), topology);
}

std::string save_structure(const Accel& accel, const SceneView& view, const BuildConfig& config) {
  const std::string name = accel.name();
  ATRACER_CHECK(name.size() < kNameBytes, "structure name too long for the file header");
  BlobWriter body;
  accel.save(body);  // a structure that cannot be saved throws its own reason here
  BlobWriter out;
  out.data().append(kMagic, sizeof kMagic);
  out.pod<std::uint32_t>(kStructureFormatVersion);
  out.pod<std::uint32_t>(static_cast<std::uint32_t>(simd::kNativeWidth));
  char name_field[kNameBytes] = {};
  std::copy(name.begin(), name.end(), name_field);  // NUL-padded by the initialiser
  out.data().append(name_field, kNameBytes);
  out.pod<std::uint64_t>(view.triangle_count());
  out.pod<std::uint64_t>(view.positions.size());
  out.pod<std::uint64_t>(scene_hash(view));
  out.pod<std::uint32_t>(config.bins);
  out.pod<std::uint32_t>(config.max_leaf);
  out.pod<float>(config.cost_traversal);
  out.pod<float>(config.cost_intersect);
  out.pod<std::uint32_t>((accel.watertight() ? 1u : 0u) | (accel.leaf_layout() == LeafLayout::index ? 2u : 0u) |
                         (accel.tree_quality() == BuildQuality::high ? 4u : 0u));
  out.pod<std::uint32_t>(0);
  out.pod<std::uint64_t>(body.data().size());
  ATRACER_CHECK(out.data().size() == kStructureHeaderBytes - 8, "structure header size");
  std::string& bytes = out.data();
  const std::uint64_t checksum = file_checksum(bytes, body.data());
  out.pod(checksum);
  bytes += body.data();
  return std::move(bytes);
}

void save_structure_file(const std::string& path, const Accel& accel, const SceneView& view, const BuildConfig& config) {
  write_file_atomic(path, save_structure(accel, view, config));
}

bool starts_like_structure_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  char magic[sizeof kMagic] = {};
  return in.read(magic, sizeof magic) && std::memcmp(magic, kMagic, sizeof kMagic) == 0;
}

StructureFileInfo read_structure_header(std::string_view bytes, const std::string& path) {
  BlobReader in(bytes, path);
  if (bytes.size() < sizeof kMagic || std::memcmp(bytes.data(), kMagic, sizeof kMagic) != 0)
    throw Error(path, 0, "not an atracer structure file (no ATRSTRUC magic; write one with 'atracer build -o')");
  if (bytes.size() < kStructureHeaderBytes)
    throw in.truncated(std::to_string(bytes.size()) + " bytes, shorter than the " + std::to_string(kStructureHeaderBytes) +
                       "-byte header");
  in.pod<std::uint64_t>("the magic");
  StructureFileInfo info;
  info.version = in.pod<std::uint32_t>("the version");
  if (info.version != kStructureFormatVersion)
    throw Error(path, 0, "structure format version " + std::to_string(info.version) + "; this build reads version " +
                             std::to_string(kStructureFormatVersion) + " (rebuild the file with this atracer)");
  info.simd_width = in.pod<std::uint32_t>("the SIMD width");
  if (info.simd_width != static_cast<std::uint32_t>(simd::kNativeWidth))
    throw Error(path, 0, "written by a build with " + std::to_string(info.simd_width) + "-wide SIMD; this build is " +
                             std::to_string(simd::kNativeWidth) + "-wide (rebuild the file here)");
  const auto name = in.pod<std::array<char, kNameBytes>>("the structure name");
  const auto end = std::find(name.begin(), name.end(), '\0');
  if (end == name.end() || std::any_of(end, name.end(), [](char c) { return c != '\0'; }))
    throw in.corrupt("the structure name is not NUL-terminated");
  info.structure.assign(name.begin(), end);
  for (char c : info.structure)
    if (!((c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '-'))
      throw in.corrupt("the structure name " + quote_token(info.structure) + " is not a structure's name");
  info.triangles = in.pod<std::uint64_t>("the triangle count");
  info.vertices = in.pod<std::uint64_t>("the vertex count");
  info.scene_hash = in.pod<std::uint64_t>("the scene hash");
  info.config.bins = in.pod<std::uint32_t>("the bins");
  info.config.max_leaf = in.pod<std::uint32_t>("the leaf size");
  info.config.cost_traversal = in.pod<float>("K_T");
  info.config.cost_intersect = in.pod<float>("K_I");
  const auto flags = in.pod<std::uint32_t>("the flags");
  if (flags > 7 || in.pod<std::uint32_t>("the reserved field") != 0) throw in.corrupt("unknown flags in the header");
  info.config.watertight = (flags & 1u) != 0;
  info.config.leaf_layout = (flags & 2u) != 0 ? LeafLayout::index : LeafLayout::copy;
  info.config.quality = (flags & 4u) != 0 ? BuildQuality::high : BuildQuality::medium;  // spatial splits: a triangle in two leaves
  try {
    info.config.validate();
  } catch (const Error& e) {
    throw in.corrupt(std::string("the build configuration is invalid: ") + e.what());
  }
  info.body_bytes = in.pod<std::uint64_t>("the body size");
  in.pod<std::uint64_t>("the checksum");
  const std::uint64_t have = bytes.size() - kStructureHeaderBytes;
  if (info.body_bytes > have)
    throw in.truncated("the body is " + std::to_string(have) + " of " + std::to_string(info.body_bytes) + " bytes");
  if (info.body_bytes < have)
    throw in.corrupt(std::to_string(have - info.body_bytes) + " bytes after the end of the structure");
  return info;
}

std::unique_ptr<Accel> load_structure(std::string_view bytes, const std::string& path, const SceneView& view,
                                      StructureFileInfo* info_out) {
  const StructureFileInfo info = read_structure_header(bytes, path);
  std::unique_ptr<Accel> accel;
  try {
    accel = make_accel(info.structure);
  } catch (const Error& e) {
    throw Error(path, 0, std::string("the file holds a structure this build cannot make: ") + e.what());
  }
  if (!accel->supports_save()) throw Error(path, 0, "structure '" + info.structure + "' cannot be loaded from a file");
  if (info.triangles != view.triangle_count() || info.vertices != view.positions.size())
    throw Error(path, 0, "built for a scene of " + std::to_string(info.triangles) + " triangles and " +
                             std::to_string(info.vertices) + " vertices; this one has " +
                             std::to_string(view.triangle_count()) + " and " + std::to_string(view.positions.size()));
  const std::uint64_t hash = scene_hash(view);
  if (info.scene_hash != hash)
    throw Error(path, 0, "built for a different scene: the topology or the positions differ (scene hash " +
                             hex(info.scene_hash) + " in the file, " + hex(hash) + " for this scene; a saved " +
                             "structure matches the frame it was built or refitted for)");
  const std::string_view body = bytes.substr(kStructureHeaderBytes);
  std::uint64_t stored_hash;
  std::memcpy(&stored_hash, bytes.data() + kStructureHeaderBytes - sizeof stored_hash, sizeof stored_hash);
  BlobReader in(body, path);
  if (file_checksum(bytes, body) != stored_hash) throw in.corrupt("the checksum does not match (a byte of the file changed)");
  accel->load(in, info.config, view);
  if (in.remaining() != 0) throw in.corrupt(std::to_string(in.remaining()) + " bytes left after the structure");
  // A structure that always keeps copies (bvh, sbvh, bvh8, brute) never writes the index flag.
  if (accel->leaf_layout() != info.config.leaf_layout)
    throw in.corrupt("the header says the leaves hold triangle indices, which " + info.structure + " never keeps");
  // The checks above make the file safe to trace, not right: a file edited
  // with its checksum and scene hash recomputed can hold any boxes, planes
  // or axes. So every structure that refits is refitted here to the scene it
  // is loaded for: each box, interval, plane and leaf copy is recomputed from
  // the real geometry, the tree's shape stays the file's, and every answer is
  // right. Linear in nodes plus triangles (the cost of one refit, a fraction
  // of a build); for a genuine file it changes nothing, since a refit to the
  // frame a structure was built for reproduces it bit for bit. The kd-tree,
  // which cannot refit, checks on load that its tree is conservative
  // (KdTree::load).
  if (accel->supports_refit()) {
    try {
      accel->refit(view);
    } catch (const Error& e) {
      throw in.corrupt(std::string("the refit after loading failed: ") + e.what());
    }
  }
  if (info_out) *info_out = info;
  return accel;
}

std::unique_ptr<Accel> load_structure_file(const std::string& path, const SceneView& view, StructureFileInfo* info) {
  const std::string bytes = read_input_file(path, "structure file");
  return load_structure(bytes, path, view, info);
}

}  // namespace atracer
