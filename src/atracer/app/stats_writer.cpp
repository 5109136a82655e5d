#include "atracer/app/stats_writer.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "atracer/util/error.h"
#include "atracer/util/fs.h"

namespace atracer {

StatsWriter::StatsWriter(const std::string& path, std::string structure, std::string scene, unsigned threads,
                         unsigned width, unsigned height)
    : path_(path), structure_(std::move(structure)), scene_(std::move(scene)), threads_(threads), width_(width),
      height_(height) {
  const std::string ext = std::filesystem::path(path).extension().string();
  json_ = ext == ".json" || ext == ".jsonl";
  const auto parent = std::filesystem::path(path).parent_path();
  std::error_code ec;
  if (!parent.empty()) std::filesystem::create_directories(parent, ec);
  // Fail now if the file cannot be written, but truncate nothing until the first row.
  if (is_directory_path(path)) throw Error(path, 0, "the stats file is a folder");
  const std::string dir = parent.empty() ? "." : parent.string();
  if (path_exists(path) ? ::access(path.c_str(), W_OK) != 0 : ::access(dir.c_str(), W_OK) != 0)
    throw Error(path, 0, "cannot open the stats file for writing: " + std::string(std::strerror(errno)));
}

StatsWriter::~StatsWriter() {
  if (fd_ >= 0) ::close(fd_);
}

void StatsWriter::append(const std::string& text) {
  if (fd_ < 0) {
    fd_ = ::open(path_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd_ < 0) throw Error(path_, 0, "cannot open the stats file for writing: " + std::string(std::strerror(errno)));
    if (!json_)
      append("frame,update,update_ms,render_ms,rays,nodes_visited,tris_tested,node_bytes,ref_bytes,triangle_bytes,"
             "memory_bytes,nodes,triangles,structure,scene,threads,width,height\n");
  }
  // One write(2) per row: a process killed at any point leaves whole rows.
  std::size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::write(fd_, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) throw Error(path_, 0, "write to the stats file failed: " + std::string(std::strerror(errno)));
    done += static_cast<std::size_t>(n);
  }
}

void StatsWriter::write(const FrameStats& s) {
  char buf[1024];
  const std::size_t mem = s.node_bytes + s.ref_bytes + s.triangle_bytes;
  if (json_) {
    std::snprintf(buf, sizeof buf,
                  "{\"frame\":%zu,\"update\":\"%s\",\"update_ms\":%.4f,\"render_ms\":%.4f,\"rays\":%llu,"
                  "\"nodes_visited\":%llu,\"tris_tested\":%llu,\"node_bytes\":%zu,\"ref_bytes\":%zu,"
                  "\"triangle_bytes\":%zu,\"memory_bytes\":%zu,\"nodes\":%zu,\"triangles\":%zu,\"structure\":\"%s\","
                  "\"threads\":%u,\"width\":%u,\"height\":%u}\n",
                  s.frame, s.rebuilt ? "build" : "refit", s.update_ms, s.render_ms,
                  static_cast<unsigned long long>(s.rays), static_cast<unsigned long long>(s.nodes_visited),
                  static_cast<unsigned long long>(s.tris_tested), s.node_bytes, s.ref_bytes, s.triangle_bytes, mem,
                  s.node_count, s.triangles, structure_.c_str(), threads_, width_, height_);
  } else {
    std::snprintf(buf, sizeof buf, "%zu,%s,%.4f,%.4f,%llu,%llu,%llu,%zu,%zu,%zu,%zu,%zu,%zu,%s,%s,%u,%u,%u\n", s.frame,
                  s.rebuilt ? "build" : "refit", s.update_ms, s.render_ms, static_cast<unsigned long long>(s.rays),
                  static_cast<unsigned long long>(s.nodes_visited), static_cast<unsigned long long>(s.tris_tested),
                  s.node_bytes, s.ref_bytes, s.triangle_bytes, mem, s.node_count, s.triangles, structure_.c_str(),
                  scene_.c_str(), threads_, width_, height_);
  }
  append(buf);
}

}  // namespace atracer
