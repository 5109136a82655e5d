#include "atracer/app/stats_writer.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "atracer/util/error.h"
#include "atracer/util/file_io.h"
#include "atracer/util/fs.h"
#include "atracer/util/parse.h"

namespace atracer {

StatsWriter::StatsWriter(const std::string& path, std::string structure, std::string scene, unsigned threads,
                         unsigned width, unsigned height)
    : path_(path), structure_(std::move(structure)), scene_(std::move(scene)), threads_(threads), width_(width),
      height_(height) {
  const std::string ext = std::filesystem::path(path).extension().string();
  json_ = ext == ".json" || ext == ".jsonl";
  const auto parent = std::filesystem::path(path).parent_path();
  std::error_code ec;
  if (!parent.empty() && !std::filesystem::create_directories(parent, ec) && ec)
    throw Error(path, 0, "cannot create the stats file's folder " + parent.string() + ": " + ec.message());
  // Fail now if the file cannot be written, but truncate nothing until the first row.
  if (is_directory_path(path)) throw Error(path, 0, "the stats file is a folder");
  const std::string dir = parent.empty() ? "." : parent.string();
  if (path_exists(path) ? ::access(path.c_str(), W_OK) != 0 : ::access(dir.c_str(), W_OK) != 0)
    throw Error(path, 0, "cannot open the stats file for writing: " + std::string(std::strerror(errno)));
}

StatsWriter::~StatsWriter() {
  if (fd_ >= 0) ::close(fd_);
}

namespace {
constexpr std::size_t kCsvColumns = 20;
/// Fields of one CSV line (RFC 4180 quotes).
std::size_t csv_field_count(const std::string& line) {
  std::size_t fields = 1;
  bool quoted = false;
  for (const char c : line) {
    if (c == '"') quoted = !quoted;
    else if (c == ',' && !quoted) ++fields;
  }
  return fields;
}
constexpr const char* kCsvHeader =
    "frame,update,update_ms,render_ms,rays,nodes_visited,tris_tested,node_bytes,ref_bytes,triangle_bytes,"
    "memory_bytes,nodes,triangles,structure,scene,threads,width,height,sah_cost,rebuild_reason\n";
}  // namespace

std::map<std::size_t, std::string> StatsWriter::existing_rows() {
  std::map<std::size_t, std::string> rows;
  if (!path_exists(path_)) return rows;
  const std::string text = read_input_file(path_, "stats file");
  if (!json_ && !text.empty() && text.find('\n') == std::string::npos)
    throw Error(path_, 1, "--resume keeps the rows of this stats file, but it has no header line: give another -statsFile");
  std::size_t line_no = 0, at = 0;
  while (at < text.size()) {
    const std::size_t end = text.find('\n', at);
    if (end == std::string::npos) break;  // a row cut short by a killed run: dropped
    const std::string line = text.substr(at, end - at + 1);
    at = end + 1;
    ++line_no;
    if (!json_ && line_no == 1) {
      if (line != kCsvHeader)
        throw Error(path_, 1, "--resume keeps the rows of this stats file, but its header is not atracer's: give another -statsFile");
      continue;
    }
    std::size_t frame = 0;
    bool ok = false;
    if (json_) {
      const auto j = nlohmann::json::parse(line, nullptr, /*allow_exceptions=*/false);
      if (j.is_object() && j.contains("frame") && j["frame"].is_number_unsigned()) {
        frame = j["frame"].get<std::size_t>();
        ok = true;
      }
    } else {
      const auto comma = line.find(',');
      ok = comma != std::string::npos && comma > 0 &&
           try_parse_number(std::string_view(line).substr(0, comma), frame) == ParseStatus::Ok &&
           csv_field_count(line) == kCsvColumns;
    }
    if (!ok)
      throw Error(path_, line_no, "--resume keeps the rows of this stats file, but this line is not a stats row: give another -statsFile");
    rows[frame] = line;
  }
  replace_atomically_ = true;
  return rows;
}

void StatsWriter::write_rows(const std::string& rows) {
  if (fd_ < 0 && replace_atomically_) {
    write_file_atomic(path_, (json_ ? std::string() : std::string(kCsvHeader)) + rows);
    fd_ = open_output_fd(path_, O_APPEND);
    return;
  }
  append(rows);
}

void StatsWriter::append(const std::string& text) {
  if (fd_ < 0) {
    fd_ = open_output_fd(path_, O_CREAT | O_TRUNC);
    if (!json_) append(kCsvHeader);
  }
  // One write(2) per row: a process killed at any point leaves whole rows.
  // A row cut short (a full disk, ulimit -f) is cut off again: the file ends at its last whole row.
  const off_t row_start = ::lseek(fd_, 0, SEEK_CUR);
  std::size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::write(fd_, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int e = n < 0 ? errno : EIO;
      if (row_start >= 0 && done > 0) (void)::ftruncate(fd_, row_start);
      throw Error(path_, 0, "write to the stats file failed: " + std::string(std::strerror(e)));
    }
    done += static_cast<std::size_t>(n);
  }
}

namespace {

/// A CSV field per RFC 4180: quoted when it holds a comma, a quote, CR or LF; quotes doubled.
std::string csv_field(const std::string& v) {
  if (v.find_first_of(",\"\r\n") == std::string::npos) return v;
  std::string out = "\"";
  for (char c : v) {
    if (c == '"') out += '"';
    out += c;
  }
  return out + '"';
}

/// A JSON string literal, by nlohmann::json: quotes, backslashes and control
/// characters escaped, ASCII only, and bytes that are not UTF-8 (a Latin-1 file
/// name) written as U+FFFD, so every line stays valid JSON.
std::string json_string(const std::string& v) {
  return nlohmann::json(v).dump(-1, ' ', /*ensure_ascii=*/true, nlohmann::json::error_handler_t::replace);
}

std::string fixed4(double v) {
  char b[64];
  std::snprintf(b, sizeof b, "%.4f", v);
  return b;
}

}  // namespace

const char* rebuild_reason_name(RebuildReason r) {
  switch (r) {
    case RebuildReason::none: return "";
    case RebuildReason::start: return "start";
    case RebuildReason::gap: return "gap";
    case RebuildReason::period: return "period";
    case RebuildReason::sah: return "sah";
    case RebuildReason::no_refit: return "no-refit";
    case RebuildReason::async: return "sah-async";
    case RebuildReason::swap: return "swap";
  }
  return "";
}

std::string StatsWriter::format(const FrameStats& s) const {
  const std::size_t mem = s.node_bytes + s.ref_bytes + s.triangle_bytes;
  const std::string update = s.rebuilt ? "build" : "refit";
  std::string row;
  row.reserve(256 + structure_.size() + scene_.size());
  auto n = [](auto v) { return std::to_string(v); };
  if (json_) {
    row += "{\"frame\":" + n(s.frame) + ",\"update\":\"" + update + "\",\"update_ms\":" + fixed4(s.update_ms) +
           ",\"render_ms\":" + fixed4(s.render_ms) + ",\"rays\":" + n(s.rays) + ",\"nodes_visited\":" + n(s.nodes_visited) +
           ",\"tris_tested\":" + n(s.tris_tested) + ",\"node_bytes\":" + n(s.node_bytes) + ",\"ref_bytes\":" + n(s.ref_bytes) +
           ",\"triangle_bytes\":" + n(s.triangle_bytes) + ",\"memory_bytes\":" + n(mem) + ",\"nodes\":" + n(s.node_count) +
           ",\"triangles\":" + n(s.triangles) + ",\"structure\":" + json_string(structure_) + ",\"scene\":" + json_string(scene_) + ",\"threads\":" + n(threads_) +
           ",\"width\":" + n(width_) + ",\"height\":" + n(height_) + ",\"sah_cost\":" + fixed4(s.sah_cost) +
           ",\"rebuild_reason\":" + json_string(rebuild_reason_name(s.rebuild_reason)) + "}\n";
  } else {
    row += n(s.frame) + "," + update + "," + fixed4(s.update_ms) + "," + fixed4(s.render_ms) + "," + n(s.rays) + "," +
           n(s.nodes_visited) + "," + n(s.tris_tested) + "," + n(s.node_bytes) + "," + n(s.ref_bytes) + "," +
           n(s.triangle_bytes) + "," + n(mem) + "," + n(s.node_count) + "," + n(s.triangles) + "," + csv_field(structure_) +
           "," + csv_field(scene_) + "," + n(threads_) + "," + n(width_) + "," + n(height_) + "," + fixed4(s.sah_cost) + "," +
           rebuild_reason_name(s.rebuild_reason) + "\n";
  }
  return row;
}

}  // namespace atracer
