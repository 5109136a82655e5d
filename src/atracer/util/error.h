#pragma once
/// \file The one exception type of the library. The library never prints and
/// never exits: it throws Error with a message a user can act on, and the
/// command-line front end reports it.
#include <cstddef>
#include <stdexcept>
#include <string>

namespace atracer {

/// An error a user can act on: what was wrong, and where (file and line) when known.
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error(what) {}
  /// "FILE:LINE: WHAT" (line 0 omits the line).
  Error(const std::string& file, std::size_t line, const std::string& what)
      : std::runtime_error(format(file, line, what)), file_(file), line_(line) {}

  const std::string& file() const { return file_; }
  std::size_t line() const { return line_; }

 private:
  static std::string format(const std::string& file, std::size_t line, const std::string& what) {
    std::string s;
    s.reserve(file.size() + what.size() + 24);
    s.append(file);
    if (line > 0) s.append(":").append(std::to_string(line));
    s.append(": ").append(what);
    return s;
  }
  std::string file_;
  std::size_t line_ = 0;
};

}  // namespace atracer

/// Internal invariant check: always on, throws atracer::Error with both the
/// condition text and the location; for conditions that user input can reach.
#define ATRACER_CHECK(cond, msg)                                                                 \
  do {                                                                                           \
    if (!(cond))                                                                                 \
      throw ::atracer::Error(std::string(__FILE__) + ":" + std::to_string(__LINE__) + ": check " \
                             "failed: " #cond ": " + std::string(msg));                          \
  } while (0)
