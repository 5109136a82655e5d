// The AFF loader's tokens (aff_lexer.h): comments, braces, words, numbers
// and counts, each error naming the file and the line of its token.
#include "atracer/scene/aff_lexer.h"

#include <cctype>
#include <cmath>
#include <cstdlib>

#include "atracer/util/error.h"
#include "atracer/util/file_io.h"
#include "atracer/util/parse.h"

namespace atracer::aff {

Lexer::Lexer(std::string path) : path_(std::move(path)) {
  text_ = read_input_file(path_, "AFF file");
}

bool Lexer::next(std::string& tok) {
  if ((++tokens_ & 0xfffff) == 0) check_interrupt(path_);
  for (;;) {
    while (pos_ < text_.size() && std::isspace(static_cast<unsigned char>(text_[pos_]))) {
      if (text_[pos_] == '\n') ++line_;
      ++pos_;
    }
    if (pos_ >= text_.size()) { token_line_ = line_; return false; }
    if (text_[pos_] == '#' || text_[pos_] == '%') {
      while (pos_ < text_.size() && text_[pos_] != '\n') ++pos_;
      continue;
    }
    break;
  }
  token_line_ = line_;
  if (text_[pos_] == '{' || text_[pos_] == '}') { tok.assign(1, text_[pos_++]); return true; }
  const std::size_t b = pos_;
  while (pos_ < text_.size() && !std::isspace(static_cast<unsigned char>(text_[pos_])) && text_[pos_] != '{' &&
         text_[pos_] != '}' && text_[pos_] != '#' && text_[pos_] != '%')
    ++pos_;
  tok.assign(text_, b, pos_ - b);
  return true;
}

bool Lexer::peek(std::string& tok) {
  const std::size_t p = pos_, l = line_, tl = token_line_;
  const bool ok = next(tok);
  pos_ = p; line_ = l; token_line_ = tl;
  return ok;
}

void Lexer::fail(const std::string& what) const { throw Error(path_, token_line_, what); }

std::string Lexer::word(const char* what) {
  std::string t;
  if (!next(t)) fail(std::string("unexpected end of file: expected ") + what);
  return t;
}

float Lexer::number(const char* what) {
  const std::string t = word(what);
  char* end = nullptr;
  const float v = std::strtof(t.c_str(), &end);
  if (end == t.c_str() || *end != '\0') fail(std::string("expected ") + what + ", got " + quote_token(t));
  if (!std::isfinite(v)) {
    // 1e39 is a finite number, just not a float: say which.
    const double d = std::strtod(t.c_str(), nullptr);
    if (std::isfinite(d)) fail(std::string(what) + " " + quote_token(t) + " is beyond the single-precision range (+-3.4e38)");
    fail(std::string(what) + " " + quote_token(t) + " is not finite");
  }
  return v;
}

Vec3 Lexer::vec3(const char* what) { const float x = number(what), y = number(what), z = number(what); return {x, y, z}; }

long Lexer::integer(const char* what) {
  const std::string t = word(what);
  char* end = nullptr;
  const long v = std::strtol(t.c_str(), &end, 10);
  if (end == t.c_str() || *end != '\0') fail(std::string("expected ") + what + " (a whole number), got " + quote_token(t));
  return v;
}

std::size_t Lexer::count(const char* what, std::size_t min_chars) {
  const long n = integer(what);
  if (n < 0) fail(std::string(what) + " must not be negative, got " + std::to_string(n));
  // Divided, not multiplied: n * min_chars overflows for n near 2^64 / 6 (vertices 3074457345618258603).
  if (static_cast<std::size_t>(n) > (remaining() + 1) / min_chars)
    fail(std::string(what) + " " + std::to_string(n) + " is larger than the rest of the file could hold");
  return static_cast<std::size_t>(n);
}

void Lexer::expect(const char* tok) {
  const std::string t = word(tok);
  if (t != tok) fail(std::string("expected '") + tok + "', got " + quote_token(t));
}

bool Lexer::next_is_number() {
  std::string t;
  if (!peek(t)) return false;
  char* end = nullptr;
  std::strtof(t.c_str(), &end);
  return end != t.c_str() && *end == '\0';
}

}  // namespace atracer::aff
