// The PLY loader's direct path (ply_format.h's load_direct, issue 46's
// 1 GB/s): a binary body in the host's byte order read straight from the
// file into the scene's arrays, without a copy of the whole file. That copy
// was a fresh array as large as the file, page-faulted in, zeroed and
// written before a byte of it was read: at 1.6M triangles a third of the
// load. Positions of three floats a record are read into their array as
// they are; other vertex layouts and the faces go through one buffer of a
// few MiB, unpacked in parallel (ply_format.h's unpack_*). Anything else
// (ASCII, the other byte order, polygons, other elements, a bad value,
// trailing bytes) is left to the caller's reader of the whole file, which
// names what is wrong.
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
/// The buffer records are read through.
constexpr std::size_t kBufferBytes = std::size_t{4} << 20;

/// Reads `count` records of `record` bytes from `offset` through `buffer`,
/// a buffer's worth at a time, and hands each piece's records to
/// unpack(bytes, first record, records) on `threads` threads; false where
/// the file ends first or an unpack says no.
template <class Unpack>
bool read_records(const InputFile& file, const std::string& path, std::uint64_t offset, std::size_t count, std::size_t record,
                  std::vector<char>& buffer, unsigned threads, Unpack&& unpack) {
  const std::size_t per_piece = std::max<std::size_t>(1, kBufferBytes / record);
  if (buffer.size() < std::min(count, per_piece) * record) buffer.resize(std::min(count, per_piece) * record);
  for (std::size_t done = 0; done < count;) {
    check_interrupt(path);
    const std::size_t n = std::min(per_piece, count - done);
    if (!file.read_at(offset + done * record, buffer.data(), n * record)) return false;
    std::atomic<bool> bad{false};
    parallel_chunks(n, threads, [&](std::size_t begin, std::size_t end) {
      if (!unpack(buffer.data() + begin * record, done + begin, end - begin)) bad = true;
    }, 65536);
    if (bad) return false;
    done += n;
  }
  return true;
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
  std::vector<char> buffer;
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
        // x y z and nothing else: the records are the array. Read a piece at a time, then checked in parallel.
        for (std::size_t done = 0; done < e.count;) {
          check_interrupt(path);
          const std::size_t n = std::min(e.count - done, kBufferBytes / sizeof(Vec3));
          if (!file.read_at(at + done * sizeof(Vec3), pos + done, n * sizeof(Vec3))) return std::nullopt;
          done += n;
        }
        std::atomic<bool> bad{false};
        parallel_chunks(e.count, threads, [&](std::size_t begin, std::size_t end) {
          for (std::size_t i = begin; i < end; ++i)
            if (!std::isfinite(pos[i].x) || !std::isfinite(pos[i].y) || !std::isfinite(pos[i].z)) bad = true;
        }, 65536);
        if (bad) return std::nullopt;
      } else if (!read_records(file, path, at, e.count, layout->stride, buffer, threads,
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
    if (!read_records(file, path, at, e.count, kTriangleBytes, buffer, threads,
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
