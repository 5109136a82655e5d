#pragma once
/// \file Memory checks made before large allocations: a scene, an image or a
/// frame sequence too big for this machine fails with a message saying how
/// much it needs and how much there is, instead of the process being killed
/// by the OOM killer halfway through.
#include <cstdint>
#include <string>

namespace atracer {

/// Bytes this process may still allocate: MemAvailable from /proc/meminfo
/// (else physical memory), capped by RLIMIT_AS and by $ATRACER_MEMORY_LIMIT
/// (a byte count with an optional K, M or G suffix, for shared machines and
/// tests). Unknown: the largest uint64.
std::uint64_t available_memory();

/// Parses "123", "64K", "512M", "2G" (powers of 1024). Throws Error on
/// anything else, naming `what`.
std::uint64_t parse_byte_count(const std::string& text, const std::string& what);

/// Approximate bytes a loaded and built scene needs: positions of the frames
/// held in memory, indices and material ids, a structure (~64 bytes per
/// triangle, the largest measured) and one frame's working positions.
std::uint64_t scene_memory_estimate(std::uint64_t vertices, std::uint64_t triangles, std::uint64_t stored_frames);

/// Throws Error(where, 0, "WHAT needs about N MiB of memory but only M MiB is
/// available ...") when bytes > available_memory(). `what` describes the
/// allocation ("a scene of 5 vertices and 7 triangles").
void require_memory(std::uint64_t bytes, const std::string& what, const std::string& where);

/// "512 B", "3.2 KiB", "1.5 GiB".
std::string format_bytes(std::uint64_t bytes);

}  // namespace atracer
