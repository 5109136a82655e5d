#pragma once
// Shared by the libFuzzer targets: the loaders take paths, so each input is
// written to a file in a per-process folder. An atracer::Error is the
// expected answer to bad input; anything else (a crash, another exception, an
// allocation beyond libFuzzer's limit) is a finding.
#include <unistd.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>

namespace atracer::fuzz {

inline std::string write_input(const char* name, const std::uint8_t* data, std::size_t size) {
  static const std::string dir = [] {
    const auto d = std::filesystem::temp_directory_path() / ("atracer-fuzz-" + std::to_string(getpid()));
    std::filesystem::create_directories(d);
    return d.string();
  }();
  std::string path = dir + "/" + name;
  std::ofstream(path, std::ios::binary).write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  return path;
}

}  // namespace atracer::fuzz
