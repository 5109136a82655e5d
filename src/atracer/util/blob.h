#pragma once
/// \file Byte buffers for the saved-structure format: BlobWriter appends
/// trivially copyable values and arrays in the machine's byte order,
/// BlobReader reads them back and turns every short or malformed read into an
/// Error that names the file. An array is a 64-bit count and then its bytes;
/// the reader checks the count against what is left before allocating.
#include <cstdint>
#include <cstddef>
#include <cstring>
#include <iterator>
#include <string>
#include <string_view>
#include <type_traits>

#include "atracer/util/error.h"

namespace atracer {

class BlobWriter {
 public:
  template <class T>
  void pod(const T& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    data_.append(reinterpret_cast<const char*>(&v), sizeof(T));
  }
  void flag(bool v) { pod<std::uint8_t>(v ? 1 : 0); }
  /// A count and the elements of any contiguous container of trivially copyable T.
  template <class Vec>
  void array(const Vec& v) {
    using T = typename Vec::value_type;
    static_assert(std::is_trivially_copyable_v<T>);
    pod<std::uint64_t>(v.size());
    data_.append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
  }
  std::string& data() { return data_; }

 private:
  std::string data_;
};

class BlobReader {
  /// A forward iterator over Ts stored at any byte address.
  template <class T>
  struct Unaligned {
    using iterator_category = std::forward_iterator_tag;
    using value_type = T;
    using difference_type = std::ptrdiff_t;
    using pointer = const T*;
    using reference = T;
    const char* p;
    T operator*() const {
      T v;
      std::memcpy(static_cast<void*>(&v), p, sizeof(T));
      return v;
    }
    Unaligned& operator++() {
      p += sizeof(T);
      return *this;
    }
    Unaligned operator++(int) {
      Unaligned old = *this;
      p += sizeof(T);
      return old;
    }
    bool operator==(const Unaligned& o) const { return p == o.p; }
  };

 public:
  /// `path` names the file in errors; `bytes` must outlive the reader.
  BlobReader(std::string_view bytes, std::string path) : p_(bytes.data()), end_(bytes.data() + bytes.size()), path_(std::move(path)) {}

  template <class T>
  T pod(const char* what) {
    static_assert(std::is_trivially_copyable_v<T>);
    need(sizeof(T), what);
    T v;
    std::memcpy(&v, p_, sizeof(T));
    p_ += sizeof(T);
    return v;
  }
  bool flag(const char* what) {
    const auto b = pod<std::uint8_t>(what);
    if (b > 1) throw corrupt(std::string(what) + " is " + std::to_string(b) + ", not 0 or 1");
    return b == 1;
  }
  template <class Vec>
  void array(Vec& v, const char* what) {
    using T = typename Vec::value_type;
    static_assert(std::is_trivially_copyable_v<T>);
    const auto n = pod<std::uint64_t>(what);
    if (n > remaining() / sizeof(T))
      throw truncated(std::string(what) + ": a count of " + std::to_string(n) + " entries of " + std::to_string(sizeof(T)) +
                      " bytes, but only " + std::to_string(remaining()) + " bytes are left");
    // Element by element from the (unaligned) bytes: no zero-fill of the
    // destination first, which resize() would do.
    const Unaligned<T> first{p_};
    v.assign(first, Unaligned<T>{p_ + n * sizeof(T)});
    p_ += n * sizeof(T);
  }
  std::size_t remaining() const { return static_cast<std::size_t>(end_ - p_); }
  const std::string& path() const { return path_; }
  /// The error for content that cannot be what a build wrote.
  Error corrupt(const std::string& what) const { return Error(path_, 0, "corrupt structure file: " + what); }
  Error truncated(const std::string& what) const { return Error(path_, 0, "truncated or corrupt structure file: " + what); }

 private:
  void need(std::size_t n, const char* what) const {
    if (remaining() < n) throw truncated(std::string("it ends inside ") + what);
  }
  const char* p_;
  const char* end_;
  std::string path_;
};

}  // namespace atracer
