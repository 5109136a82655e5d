#pragma once
/// \file Per-frame statistics (thesis: -statsFile). Each row goes to the file
/// in one write(2) as its frame finishes, so a killed or interrupted run keeps
/// every finished frame's row whole; an existing file is replaced only when
/// the first row is ready, so a run that fails before finishing a frame
/// leaves the previous file as it was.
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "atracer/anim/rebuild_policy.h"

namespace atracer {

/// RebuildReason and rebuild_reason_name: anim/rebuild_policy.h.

/// One frame's figures. Trivially copyable: MPI ranks send it as bytes.
/// Columns of a stats row (README, "The stats file").
inline constexpr std::size_t kStatsColumns = 22;

struct FrameStats {
  std::size_t frame = 0;        ///< Frame number within the scene.
  bool rebuilt = true;          ///< true: full build; false: refit.
  RebuildReason rebuild_reason = RebuildReason::none;
  double sah_cost = 0;          ///< Accel::sah_cost() after the update (0: not known).
  double update_ms = 0;         ///< Build or refit time.
  double render_ms = 0;
  std::uint64_t rays = 0;       ///< Primary plus secondary rays.
  std::uint64_t nodes_visited = 0;
  std::uint64_t tris_tested = 0;
  std::size_t node_bytes = 0, ref_bytes = 0, triangle_bytes = 0;
  std::size_t node_count = 0;
  std::size_t triangles = 0;
  std::size_t meshes_built = 0, meshes_refitted = 0;  ///< UpdateStats's.
};

/// Writes CSV (a header, then one row a frame), or JSON Lines when the path
/// ends in .json or .jsonl (one object a frame). Columns: see README.md.
class StatsWriter {
 public:
  StatsWriter(const std::string& path, std::string structure, std::string scene, unsigned threads, unsigned width,
              unsigned height);
  ~StatsWriter();
  StatsWriter(const StatsWriter&) = delete;
  StatsWriter& operator=(const StatsWriter&) = delete;
  void write(const FrameStats& s) { write_rows(format(s)); }
  /// The row (with its newline) write() writes for s.
  std::string format(const FrameStats& s) const;
  /// Writes whole rows, one or more, in one write(2).
  void write_rows(const std::string& rows);
  /// For --resume: the rows an existing stats file at the path holds, by frame
  /// number (none when there is no file). The first write then replaces the
  /// file atomically (write_file_atomic), so that rows carried over from it
  /// are never lost to a run killed at its start. CRLF line ends are read as
  /// LF (the rows kept end in LF). Rows that are malformed (a NUL byte, another
  /// field count, no frame number) or of another run's settings (its
  /// structure, scene, width or height differ from this writer's) are not
  /// returned, so their frames are rendered again; resume_warnings() says so.
  /// Throws Error naming the file and line when the file is not a stats file
  /// in this one's format (a CSV header not atracer's; JSON Lines of which no
  /// line is a stats row).
  std::map<std::size_t, std::string> existing_rows();
  /// What the last existing_rows() dropped, one line per reason
  /// ("FILE:LINE: --resume drops N ..."), for the caller to print as warnings.
  const std::vector<std::string>& resume_warnings() const { return resume_warnings_; }

 private:
  void append(const std::string& text);
  bool replace_atomically_ = false;
  int fd_ = -1;  ///< Opened (and truncated) at the first row.
  std::string path_;
  bool json_ = false;
  std::string structure_, scene_;
  unsigned threads_, width_, height_;
  std::vector<std::string> resume_warnings_;
};

}  // namespace atracer
