#include "atracer/app/stats_writer.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <vector>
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

StatsWriter::~StatsWriter() {
  if (fd_ >= 0) ::close(fd_);
}

namespace {
constexpr std::size_t kCsvColumns = kStatsColumns;
constexpr const char* kCsvHeader =
    "frame,update,update_ms,render_ms,rays,nodes_visited,tris_tested,node_bytes,ref_bytes,triangle_bytes,"
    "memory_bytes,nodes,triangles,structure,scene,threads,width,height,sah_cost,rebuild_reason,meshes_built,meshes_refitted\n";
/// The keys of a JSON Lines row, the CSV header's columns.
constexpr const char* kColumns[kCsvColumns] = {
    "frame", "update", "update_ms", "render_ms", "rays", "nodes_visited", "tris_tested", "node_bytes", "ref_bytes",
    "triangle_bytes", "memory_bytes", "nodes", "triangles", "structure", "scene", "threads", "width", "height",
    "sah_cost", "rebuild_reason", "meshes_built", "meshes_refitted"};
constexpr std::size_t kStructureColumn = 13, kSceneColumn = 14, kWidthColumn = 16, kHeightColumn = 17;

/// The fields of one CSV record as written (quotes kept), split at the commas outside quotes (RFC 4180).
std::vector<std::string_view> csv_raw_fields(std::string_view record) {
  std::vector<std::string_view> fields;
  bool quoted = false;
  std::size_t start = 0;
  for (std::size_t i = 0; i < record.size(); ++i) {
    if (record[i] == '"') quoted = !quoted;
    else if (record[i] == ',' && !quoted) {
      fields.push_back(record.substr(start, i - start));
      start = i + 1;
    }
  }
  fields.push_back(record.substr(start));
  return fields;
}

/// One record of an existing stats file: its text without the line end, and its first line.
struct Record {
  std::string text;
  std::size_t line;
};

/// The whole records of a stats file. A CSV record ends at a line feed outside
/// quotes (a quoted scene path may hold one), a JSON Lines record at every one;
/// a CR before it (CRLF line ends) is not part of the record. A last record
/// without its line end (cut short by a killed run) is left out.
std::vector<Record> records_of(const std::string& text, bool csv) {
  std::vector<Record> out;
  std::size_t line = 1, first_line = 1, start = 0;
  bool quoted = false;
  for (std::size_t i = 0; i < text.size(); ++i) {
    if (csv && text[i] == '"') quoted = !quoted;
    if (text[i] != '\n') continue;
    ++line;
    if (quoted) continue;
    std::size_t end = i;
    if (end > start && text[end - 1] == '\r') --end;
    out.push_back({text.substr(start, end - start), first_line});
    start = i + 1;
    first_line = line;
  }
  return out;
}

/// "N row(s) ... (line L ...)": one warning for every row dropped for one reason.
struct Dropped {
  std::size_t count = 0, first_line = 0;
  std::string first_reason;
  void add(std::size_t line, const std::string& reason) {
    if (count++ == 0) {
      first_line = line;
      first_reason = reason;
    }
  }
};
}  // namespace

std::map<std::size_t, std::string> StatsWriter::existing_rows() {
  std::map<std::size_t, std::string> rows;
  resume_warnings_.clear();
  if (!path_exists(path_)) return rows;
  const std::string text = read_input_file(path_, "stats file");
  if (!json_ && !text.empty() && text.find('\n') == std::string::npos)
    throw Error(path_, 1, "--resume keeps the rows of this stats file, but it has no header line: give another -statsFile");
  const std::vector<Record> records = records_of(text, !json_);
  const std::string header(kCsvHeader, std::strlen(kCsvHeader) - 1);
  if (!json_ && !records.empty() && records.front().text != header)
    throw Error(path_, 1, "--resume keeps the rows of this stats file, but its header is not atracer's: give another -statsFile");
  Dropped malformed, foreign;
  const std::string width = std::to_string(width_), height = std::to_string(height_);
  for (std::size_t r = json_ ? 0 : 1; r < records.size(); ++r) {
    const std::string& row = records[r].text;
    const std::size_t line = records[r].line;
    if (row.find('\0') != std::string::npos) {  // a crash can leave a block of NUL bytes in a file
      malformed.add(line, "it holds a NUL byte");
      continue;
    }
    std::size_t frame = 0;
    std::string structure, scene, w, h;
    if (json_) {
      const auto j = nlohmann::json::parse(row, nullptr, /*allow_exceptions=*/false);
      bool ok = j.is_object() && j.size() == kCsvColumns;
      for (const char* key : kColumns) ok = ok && j.contains(key);
      ok = ok && j["frame"].is_number_unsigned() && j["structure"].is_string() && j["scene"].is_string() &&
           j["width"].is_number_unsigned() && j["height"].is_number_unsigned();
      if (!ok) {
        malformed.add(line, "it is not a JSON object of the " + std::to_string(kCsvColumns) + " stats columns");
        continue;
      }
      frame = j["frame"].get<std::size_t>();
      structure = json_string(j["structure"].get<std::string>());
      scene = json_string(j["scene"].get<std::string>());
      w = std::to_string(j["width"].get<std::uint64_t>());
      h = std::to_string(j["height"].get<std::uint64_t>());
    } else {
      const std::vector<std::string_view> fields = csv_raw_fields(row);
      if (fields.size() != kCsvColumns) {
        malformed.add(line, "it has " + std::to_string(fields.size()) + " fields, not " + std::to_string(kCsvColumns));
        continue;
      }
      if (fields[0].empty() || try_parse_number(fields[0], frame) != ParseStatus::Ok) {
        malformed.add(line, "its frame " + quote_token(fields[0]) + " is not a frame number");
        continue;
      }
      structure = fields[kStructureColumn];
      scene = fields[kSceneColumn];
      w = fields[kWidthColumn];
      h = fields[kHeightColumn];
    }
    // Compared as written (CSV quoting, JSON escapes): the row of another run's settings is not this run's.
    const std::string my_structure = json_ ? json_string(structure_) : csv_field(structure_);
    const std::string my_scene = json_ ? json_string(scene_) : csv_field(scene_);
    std::string differs;
    if (structure != my_structure)
      differs = "structure " + cap_token(structure, 40) + ", not " + cap_token(my_structure, 40);
    else if (scene != my_scene) differs = "scene " + cap_token(scene, 60) + ", not " + cap_token(my_scene, 60);
    else if (w != width || h != height)
      differs = "-res " + cap_token(w, 20) + "x" + cap_token(h, 20) + ", not " + width + "x" + height;
    if (!differs.empty()) {
      foreign.add(line, differs);
      continue;
    }
    rows[frame] = row + "\n";
  }
  if (json_ && !records.empty() && rows.empty() && foreign.count == 0)
    throw Error(path_, records.front().line,
                "--resume keeps the rows of this stats file, but no line of it is a stats row: give another -statsFile");
  if (malformed.count)
    resume_warnings_.push_back(path_ + ":" + std::to_string(malformed.first_line) + ": --resume drops " +
                               std::to_string(malformed.count) + " malformed row(s) (the first: " + malformed.first_reason +
                               "); those in this run's frames are rendered again");
  if (foreign.count)
    resume_warnings_.push_back(path_ + ":" + std::to_string(foreign.first_line) + ": --resume drops " +
                               std::to_string(foreign.count) + " row(s) of another run's settings (the first: " +
                               foreign.first_reason + "); those in this run's frames are rendered again");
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
  // SEEK_END: an O_APPEND descriptor (--resume) stands at 0 until its first write,
  // and cutting a failed row off at 0 emptied the file of every kept row.
  const off_t row_start = ::lseek(fd_, 0, SEEK_END);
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
           ",\"rebuild_reason\":" + json_string(rebuild_reason_name(s.rebuild_reason)) + ",\"meshes_built\":" + n(s.meshes_built) +
           ",\"meshes_refitted\":" + n(s.meshes_refitted) + "}\n";
  } else {
    row += n(s.frame) + "," + update + "," + fixed4(s.update_ms) + "," + fixed4(s.render_ms) + "," + n(s.rays) + "," +
           n(s.nodes_visited) + "," + n(s.tris_tested) + "," + n(s.node_bytes) + "," + n(s.ref_bytes) + "," +
           n(s.triangle_bytes) + "," + n(mem) + "," + n(s.node_count) + "," + n(s.triangles) + "," + csv_field(structure_) +
           "," + csv_field(scene_) + "," + n(threads_) + "," + n(width_) + "," + n(height_) + "," + fixed4(s.sah_cost) + "," +
           rebuild_reason_name(s.rebuild_reason) + "," + n(s.meshes_built) + "," + n(s.meshes_refitted) + "\n";
  }
  return row;
}

}  // namespace atracer
