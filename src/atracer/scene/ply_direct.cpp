// The PLY loader's direct path (ply_format.h's load_direct, issue 46's
// 1 GB/s): a binary body in the host's byte order read straight from the
// file into the scene's arrays, without a copy of the whole file. That copy
// was a fresh array as large as the file, page-faulted in, zeroed and
// written before a byte of it was read: at 1.6M triangles a third of the
// load. Positions of three floats a record are read into their array as
// they are; other vertex layouts and the faces in 1 MiB pieces through a
// buffer of each worker's own (cache-sized and reused: a 4 MiB one, fresh
// each load, was most of a 1.6M-triangle load), the pieces in parallel
// (ply_format.h's unpack_*). Anything else (ASCII, the other byte order,
// polygons, other elements, a bad value, trailing bytes) is left to the
// caller's reader of the whole file, which names what is wrong.
#include <algorithm>
#include <atomic>
#include <bit>
#include <cmath>
#include <thread>

#include "atracer/scene/ply_format.h"
#include "atracer/util/aligned.h"
#include "atracer/util/error.h"
#include "atracer/util/file_io.h"
#include "atracer/util/parallel.h"

namespace atracer::ply {
namespace {

/// The header is read from the file's first bytes (a longer one: the whole-file reader's).
constexpr std::size_t kHeadBytes = std::size_t{64} << 10;
/// The pieces the body is read in, one task each (its read too: two threads
/// copy from the page cache at once), through a buffer of each worker's own.
constexpr std::size_t kPieceBytes = std::size_t{1} << 20;

/// Reads `count` records of `record` bytes from `offset`, a piece at a time
/// on `threads` threads, each piece into its worker's buffer, and hands its
/// records to unpack(bytes, first record, records); false where the file
/// ends first or an unpack says no.
template <class Unpack>
bool read_records(const InputFile& file, const std::string& path, std::uint64_t offset, std::size_t count, std::size_t record,
                  unsigned threads, Unpack&& unpack) {
  const std::size_t per_piece = std::max<std::size_t>(1, kPieceBytes / record);
  const std::size_t pieces = (count + per_piece - 1) / per_piece;
  std::vector<std::vector<char>> buffers(threads);
  std::atomic<bool> bad{false};
  parallel_for(pieces, threads, [&](std::size_t k, unsigned worker) {
    if (bad) return;
    check_interrupt(path);
    const std::size_t first = k * per_piece, n = std::min(per_piece, count - first);
    std::vector<char>& buffer = buffers[worker];
    if (buffer.size() < n * record) buffer.resize(n * record);
    if (!file.read_at(offset + first * record, buffer.data(), n * record) || !unpack(buffer.data(), first, n)) bad = true;
  });
  return !bad;
}

std::optional<Scene> read_direct(const InputFile& file, const std::string& path) {
  const std::uint64_t size = file.size();
  std::string head(static_cast<std::size_t>(std::min<std::uint64_t>(size, kHeadBytes)), '\0');
  if (head.empty() || !file.read_at(0, head.data(), head.size())) return std::nullopt;
  const Header h = read_header(path, head);
  // A header that may go on past the bytes read is the whole-file reader's.
  if (head.size() < size && h.body >= head.size()) return std::nullopt;
  if (h.format == Format::Ascii || (h.format == Format::Little) != (std::endian::native == std::endian::little))
    return std::nullopt;
  check_counts(path, h, static_cast<std::size_t>(size - h.body));
  const unsigned threads = std::max(1u, std::thread::hardware_concurrency());
  std::vector<Vec3> positions, normals;
  std::vector<std::uint32_t> indices;
  bool with_normals = false;
  std::uint64_t at = h.body;
  for (const Element& e : h.elements) {
    if (e.props.empty()) continue;  // no bytes
    const Fields f = fields_of(e);
    const std::uint64_t left = size - at;
    if (e.name == "vertex") {
      with_normals = f.normals();
      const std::optional<VertexLayout> layout = vertex_layout(e, f, with_normals);
      if (!layout || e.count > left / layout->stride) return std::nullopt;
      const std::size_t first = grow_vertices(positions, normals, e.count, with_normals);
      Vec3* const pos = positions.data() + first;
      Vec3* const nrm = with_normals ? normals.data() + first : nullptr;
      static_assert(sizeof(Vec3) == 12, "positions read as three floats a record");
      if (layout->stride == sizeof(Vec3) && layout->x == 0 && layout->y == 4 && layout->z == 8) {
        // x y z and nothing else: the records are the array, each piece read into its place and checked.
        const std::size_t per_piece = kPieceBytes / sizeof(Vec3), pieces = (e.count + per_piece - 1) / per_piece;
        std::atomic<bool> bad{false};
        parallel_for(pieces, threads, [&](std::size_t k, unsigned) {
          if (bad) return;
          check_interrupt(path);
          Vec3* const p = pos + k * per_piece;
          const std::size_t n = std::min(per_piece, e.count - k * per_piece);
          bool ok = file.read_at(at + k * per_piece * sizeof(Vec3), p, n * sizeof(Vec3));
          for (std::size_t i = 0; ok && i < n; ++i) ok = std::isfinite(p[i].x) && std::isfinite(p[i].y) && std::isfinite(p[i].z);
          if (!ok) bad = true;
        });
        if (bad) return std::nullopt;
      } else if (!read_records(file, path, at, e.count, layout->stride, threads,
                               [&](const char* bytes, std::size_t r, std::size_t n) {
                                 return unpack_vertices(*layout, bytes, n, pos + r, nrm ? nrm + r : nullptr);
                               })) {
        return std::nullopt;
      }
      at += e.count * layout->stride;
      continue;
    }
    const std::optional<bool> is_signed = face_is_signed(e, f);
    if (!is_signed || e.count > left / kTriangleBytes) return std::nullopt;  // polygons: the whole-file reader's
    const std::size_t first = indices.size();
    reserve_filled(indices, first + 3 * e.count);
    indices.resize(first + 3 * e.count);
    const std::size_t vertices = positions.size();
    if (!read_records(file, path, at, e.count, kTriangleBytes, threads,
                      [&](const char* bytes, std::size_t r, std::size_t n) {
                        return unpack_triangles(bytes, n, *is_signed, vertices, indices.data() + first + 3 * r);
                      }))
      return std::nullopt;
    at += e.count * kTriangleBytes;
  }
  if (at != size || indices.empty()) return std::nullopt;  // trailing bytes, or no faces: the whole-file reader names them
  std::vector<std::uint32_t> material_ids;
  reserve_filled(material_ids, indices.size() / 3);
  material_ids.resize(indices.size() / 3, 0);
  return make_scene(path, std::move(positions), std::move(normals), std::move(indices), std::move(material_ids));
}

}  // namespace

std::optional<Scene> load_direct(const std::string& path) {
  try {
    const InputFile file(path, "PLY file");
    return read_direct(file, path);
  } catch (const Interrupted&) {
    throw;
  } catch (const Error&) {
    return std::nullopt;  // the whole-file reader gives the error, with its line or byte
  }
}

}  // namespace atracer::ply
