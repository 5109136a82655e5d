#pragma once
/// \file Saved structures: `atracer build -o FILE` writes one, `atracer query
/// --structure-file FILE`, the C++ API and the Python module load it instead
/// of building. Format version 2, in the machine's byte order (little-endian
/// on every platform atracer builds for):
///
///   offset size  field
///        0    8  magic "ATRSTRUC"
///        8    4  format version (kStructureFormatVersion)
///       12    4  SIMD width of the build that wrote it (simd::kNativeWidth)
///       16   16  structure name, NUL-padded
///       32    8  triangle count
///       40    8  vertex count
///       48    8  scene hash: XXH3-64 of the index list, seeded into XXH3-64 of the positions
///       56   16  build configuration: bins, max_leaf (u32), K_T, K_I (f32)
///       72    4  flags: bit 0 watertight, bit 1 leaf layout index
///       76    4  reserved, 0
///       80    8  body size in bytes
///       88    8  checksum: XXH3-64 of bytes 0..87 and the body
///       96    -  body: the structure's own arrays (Accel::save)
///
/// Loading checks every field against the scene it is given and this build,
/// the body's size and the checksum, and then the structure checks its own
/// indices and tree shape, so a truncated, corrupt or mismatched file is an
/// Error and can never make a traversal read out of bounds. Bodies hold
/// triangle ids, never triangles: those come from the scene on load. A file
/// deliberately edited with its checksum and scene hash recomputed cannot
/// make answers wrong either: a structure that refits is refitted to the
/// scene after loading (linear time; every box and plane from the geometry,
/// bit-identical for a genuine file), and the kd-tree, which cannot refit,
/// checks that every triangle is in every leaf its box overlaps.
#include <cstdint>
#include <memory>
#include <string>
#include <string_view>

#include "atracer/accel/accel.h"

namespace atracer {

/// 2: sbih's and sbih2's leaves are packs of 8 (were 4).
inline constexpr std::uint32_t kStructureFormatVersion = 2;
inline constexpr std::size_t kStructureHeaderBytes = 96;

/// What a saved structure's header says.
struct StructureFileInfo {
  std::uint32_t version = 0;
  std::uint32_t simd_width = 0;
  std::string structure;
  std::uint64_t triangles = 0;
  std::uint64_t vertices = 0;
  std::uint64_t scene_hash = 0;
  BuildConfig config;
  std::uint64_t body_bytes = 0;
};

/// Hash of a frame's topology and positions, as the header stores it.
std::uint64_t scene_hash(const SceneView& view);

/// The file's bytes for a built structure and the view it was built (or last
/// refitted) from. Throws Error when the structure cannot be saved.
std::string save_structure(const Accel& accel, const SceneView& view, const BuildConfig& config);
/// save_structure() written atomically to `path`.
void save_structure_file(const std::string& path, const Accel& accel, const SceneView& view, const BuildConfig& config);

/// Whether `path` starts with the structure file magic (false when unreadable).
bool starts_like_structure_file(const std::string& path);

/// Reads and checks the header only (magic, version, SIMD width, name, size);
/// `path` names the file in errors.
StructureFileInfo read_structure_header(std::string_view bytes, const std::string& path);

/// The structure a file holds, checked against `view` (the same triangles,
/// topology and positions) and, where it refits, refitted to it (on one
/// thread). `info`, when given, receives the header.
std::unique_ptr<Accel> load_structure(std::string_view bytes, const std::string& path, const SceneView& view,
                                      StructureFileInfo* info = nullptr);
std::unique_ptr<Accel> load_structure_file(const std::string& path, const SceneView& view, StructureFileInfo* info = nullptr);

}  // namespace atracer
