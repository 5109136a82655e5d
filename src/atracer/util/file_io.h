#pragma once
/// \file Every file atracer reads or writes goes through here.
///
/// Inputs: read_input_file() reads regular files only. A folder, a device
/// (/dev/zero, /dev/urandom), a FIFO or a socket is refused with an Error
/// naming the path and what it is, so a bad path can neither hang nor eat
/// memory; the size is checked against available_memory() before reading,
/// and the read stops with Interrupted once interrupt_requested() is set.
///
/// Outputs: write_file_atomic() never leaves a partial file at PATH. For a
/// regular file (or a new one) it writes a fresh temporary in the target's
/// folder (created with O_CREAT|O_EXCL|O_NOFOLLOW under an unpredictable
/// name), checks every write, fsyncs, and renames it over PATH. A symlink
/// is followed and the file it names is replaced; the link stays. A
/// character device or a FIFO (/dev/null, /dev/stdout, a pipe) is written
/// directly, never replaced. Folders and block devices are refused.
#include <atomic>
#include <cstdint>
#include <string>
#include <string_view>

#include "atracer/util/error.h"

namespace atracer {

/// Thrown when a long load or a render was asked to stop (SIGINT, SIGTERM).
class Interrupted : public Error {
 public:
  using Error::Error;
};

/// The flag loaders poll (set by the front end's signal handler); nullptr: never.
void set_interrupt_flag(const std::atomic<bool>* flag);
/// Whether the flag is set.
bool interrupt_requested();
/// Throws Interrupted("WHERE: interrupted") when the flag is set.
void check_interrupt(const std::string& where);

/// What kind of thing a path names, for messages: "a folder", "a character
/// device", "a FIFO", "a socket", "a block device", "a regular file", "missing".
std::string describe_path_type(const std::string& path);

/// The whole content of a regular file. `what` names it in messages ("OBJ
/// file", "ray file"). Throws Error for a missing or unreadable file, for
/// anything that is not a regular file, and when it does not fit in memory.
std::string read_input_file(const std::string& path, const std::string& what = "file");

/// A regular file open for reading, with read_input_file's checks and
/// messages (a missing file, a folder, a FIFO...; throws Error).
class InputFile {
 public:
  InputFile(const std::string& path, const std::string& what);
  ~InputFile();
  InputFile(const InputFile&) = delete;
  InputFile& operator=(const InputFile&) = delete;
  /// Its size when it was opened.
  std::uint64_t size() const { return size_; }
  int fd() const { return fd_; }
  /// Reads n bytes at `offset` into out; false where the file ends before
  /// them (it shrank). Throws Error on a read error.
  bool read_at(std::uint64_t offset, void* out, std::size_t n) const;

 private:
  std::string path_;
  int fd_ = -1;
  std::uint64_t size_ = 0;
};

/// Writes data to path as described in the file comment. Throws Error
/// naming path on any failure (the temporary is then removed).
void write_file_atomic(const std::string& path, std::string_view data);

/// Opens path for writing (O_WRONLY | flags, e.g. O_CREAT | O_TRUNC), waiting
/// for a reader when it is a FIFO without one, but stopping with Interrupted
/// when interrupt_requested(). Returns a blocking fd; throws Error.
int open_output_fd(const std::string& path, int flags);

/// Whether a and b name the same file (the same device and inode when both
/// exist, else the same normalised path), so an output never overwrites an input.
bool same_file(const std::string& a, const std::string& b);

/// Checks that everything written to standard output reached it (flushes
/// std::cout and stdout). Throws Error otherwise (/dev/full, a closed stdout).
void check_stdout();

}  // namespace atracer
