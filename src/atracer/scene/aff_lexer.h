#pragma once
/// \file The tokens of an AFF file (aff_loader.cpp): words, numbers and the
/// braces `{ }`, with `#` and `%` comments to the end of the line, and the
/// line each token starts on, so that every Error names the file and the
/// line. Internal to the AFF loader (aff_*.cpp).
#include <cstddef>
#include <string>

#include "atracer/core/vec.h"

namespace atracer::aff {

class Lexer {
 public:
  /// Reads the whole file (read_input_file: regular files only).
  explicit Lexer(std::string path);
  const std::string& path() const { return path_; }
  /// The line of the last token read (or peeked).
  std::size_t line() const { return token_line_; }
  std::size_t remaining() const { return text_.size() - pos_; }

  /// Next token, or false at the end of the file. Comments (# or %) run to the end of the line.
  bool next(std::string& tok);
  /// The next token without consuming it.
  bool peek(std::string& tok);
  /// Throws Error(FILE, LINE of the last token, what).
  [[noreturn]] void fail(const std::string& what) const;

  /// The next token; the end of the file is an error naming `what` was expected.
  std::string word(const char* what);
  /// A finite single-precision number.
  float number(const char* what);
  Vec3 vec3(const char* what);
  /// A whole number (strtol).
  long integer(const char* what);
  /// A count of items of at least `min_chars` characters each: bounded by what the file could still hold.
  std::size_t count(const char* what, std::size_t min_chars);
  /// The token `tok`, else an error.
  void expect(const char* tok);
  /// Whether the next token (not consumed) reads whole as a number.
  bool next_is_number();

 private:
  std::string path_, text_;
  std::size_t pos_ = 0, line_ = 1, token_line_ = 1, tokens_ = 0;
};

}  // namespace atracer::aff
