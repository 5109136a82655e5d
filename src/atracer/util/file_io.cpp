#include "atracer/util/file_io.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <iterator>
#include <random>

#include "atracer/util/aligned.h"
#include "atracer/util/memory.h"

namespace fs = std::filesystem;

namespace atracer {
namespace {

std::atomic<const std::atomic<bool>*> g_interrupt{nullptr};

std::string type_of(const struct stat& st) {
  if (S_ISREG(st.st_mode)) return "a regular file";
  if (S_ISDIR(st.st_mode)) return "a folder";
  if (S_ISCHR(st.st_mode)) return "a character device";
  if (S_ISBLK(st.st_mode)) return "a block device";
  if (S_ISFIFO(st.st_mode)) return "a FIFO";
  if (S_ISSOCK(st.st_mode)) return "a socket";
  return "not a regular file";
}

std::string errno_text(int e) { return std::strerror(e); }

/// Closes an fd on scope exit unless released.
struct Fd {
  int fd = -1;
  ~Fd() { if (fd >= 0) ::close(fd); }
  int release() { const int f = fd; fd = -1; return f; }
};

/// Writes all of data; returns 0 or the errno of the failed write.
int write_all(int fd, std::string_view data) {
  std::size_t done = 0;
  while (done < data.size()) {
    const ssize_t n = ::write(fd, data.data() + done, data.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) return errno;
    if (n == 0) return EIO;
    done += static_cast<std::size_t>(n);
  }
  return 0;
}

/// The kernel's fs.protected_symlinks rule, applied to links atracer follows
/// itself: a symbolic link in a sticky, world-writable folder (/tmp) is followed
/// only when it belongs to the user, or to the folder's owner. Otherwise
/// another local user could plant `/tmp/NAME -> ~/precious` and have an output
/// replace that file (the link is resolved in user space, so the kernel's own
/// rule never sees it).
/// Whether something of user `owner` in the folder of `p` was put there by
/// another user: the folder is sticky and world-writable (/tmp), and `owner`
/// is neither the user nor the folder's owner (the kernel's protected_* rules).
bool planted_by_another_user(const fs::path& p, uid_t owner, fs::path& dir) {
  dir = p.has_parent_path() ? p.parent_path() : fs::path(".");
  struct stat dst{};
  if (::stat(dir.c_str(), &dst) != 0) return false;  // the open that follows reports it
  if (!(dst.st_mode & S_ISVTX) || !(dst.st_mode & S_IWOTH)) return false;
  return owner != ::geteuid() && owner != dst.st_uid;
}

void check_link_may_be_followed(const std::string& path, const fs::path& link, const struct stat& link_st) {
  fs::path dir;
  if (!planted_by_another_user(link, link_st.st_uid, dir)) return;
  throw Error(path, 0,
              "cannot write: refusing to follow the symbolic link " + link.string() + ", which belongs to user " +
                  std::to_string(link_st.st_uid) + ", not to you, in the sticky world-writable folder " + dir.string() +
                  " (another user could have planted it there)");
}

/// check_link_may_be_followed for every folder on the way to `p` that is a
/// link (/tmp/out -> ~ as --out would put the frames in the home folder).
void check_folder_links(const std::string& path, const fs::path& p) {
  fs::path prefix;
  for (auto it = p.begin(); it != p.end(); ++it) {
    prefix /= *it;
    if (std::next(it) == p.end()) break;  // the last component is the caller's
    struct stat st{};
    if (::lstat(prefix.c_str(), &st) == 0 && S_ISLNK(st.st_mode)) check_link_may_be_followed(path, prefix, st);
  }
}

/// The path a chain of symlinks ends at (the path itself when it is not a
/// link), each link, and each linked folder on the way, checked by
/// check_link_may_be_followed.
std::string resolve_links(const std::string& path) {
  fs::path p = path;
  for (int hops = 0;; ++hops) {
    check_folder_links(path, p);
    struct stat st{};
    if (::lstat(p.c_str(), &st) != 0 || !S_ISLNK(st.st_mode)) return p.string();
    if (hops >= 40) throw Error(path, 0, "cannot write: too many levels of symbolic links");
    check_link_may_be_followed(path, p, st);
    std::error_code ec;
    const fs::path target = fs::read_symlink(p, ec);
    if (ec) throw Error(path, 0, "cannot write: cannot read the symbolic link: " + ec.message());
    p = target.is_absolute() ? target : p.parent_path() / target;
  }
}

/// The kernel's fs.protected_fifos / protected_regular rule for files
/// atracer writes in place (FIFOs, the stats file): in a sticky,
/// world-writable folder, a FIFO or regular file that belongs to neither the
/// user nor the folder's owner is not written (another user made it there).
void check_owner_may_be_written(const std::string& path, const std::string& target, int fd) {
  struct stat st{};
  if (::fstat(fd, &st) != 0 || !(S_ISFIFO(st.st_mode) || S_ISREG(st.st_mode))) return;
  fs::path dir;
  if (!planted_by_another_user(fs::path(target), st.st_uid, dir)) return;
  throw Error(path, 0, std::string("cannot write: refusing to write to ") + (S_ISFIFO(st.st_mode) ? "a FIFO" : "a file") +
                           " of user " + std::to_string(st.st_uid) + ", not yours, in the sticky world-writable folder " +
                           dir.string() + " (another user could have planted it there)");
}

std::string random_suffix() {
  static std::atomic<unsigned> counter{0};
  std::random_device rd;
  std::mt19937_64 g((static_cast<std::uint64_t>(rd()) << 32) ^ rd() ^ (static_cast<std::uint64_t>(::getpid()) << 16) ^
                    counter.fetch_add(1));
  static const char alphabet[] = "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789";
  std::string s(8, 'x');
  for (char& c : s) c = alphabet[g() % (sizeof alphabet - 1)];
  return s;
}

}  // namespace

int open_output_fd(const std::string& path, int flags) {
  const std::string target = resolve_links(path);  // the same rule for links as write_file_atomic's
  // A path that is no link now is opened with O_NOFOLLOW: a link another user
  // swaps in while the scene loads (a FIFO replaced by `-> ~/precious`) is refused
  // instead of followed (and, with O_TRUNC, emptying the file it names).
  struct stat lst{};
  const bool was_link = ::lstat(path.c_str(), &lst) == 0 && S_ISLNK(lst.st_mode);
  const int nofollow = was_link ? 0 : O_NOFOLLOW;
  // O_NONBLOCK: opening a FIFO for writing would block until a reader comes, deaf to
  // signals (the open restarts). Poll instead, so Ctrl-C or SIGTERM stops the wait.
  for (;;) {
    const int fd = ::open(path.c_str(), O_WRONLY | O_CLOEXEC | O_NOCTTY | O_NONBLOCK | nofollow | flags, 0644);
    if (fd >= 0) {
      Fd guard{fd};
      check_owner_may_be_written(path, target, fd);
      const int fl = ::fcntl(fd, F_GETFL);
      if (fl >= 0) (void)::fcntl(fd, F_SETFL, fl & ~O_NONBLOCK);  // then ordinary blocking writes
      return guard.release();
    }
    if (errno == ELOOP && !was_link)
      throw Error(path, 0, "cannot open for writing: it became a symbolic link while atracer ran (refused: a planted link could name any file)");
    if (errno == ENXIO) {  // a FIFO with no reader yet
      check_interrupt(path);
      ::usleep(20000);
      continue;
    }
    if (errno == EINTR) continue;
    throw Error(path, 0, "cannot open for writing: " + errno_text(errno));
  }
}

namespace {
void write_direct(const std::string& path, std::string_view data) {
  Fd f;
  f.fd = open_output_fd(path, 0);
  if (const int e = write_all(f.fd, data)) throw Error(path, 0, "write failed: " + errno_text(e));
  if (::close(f.release()) != 0) throw Error(path, 0, "write failed: " + errno_text(errno));
}
}  // namespace

void set_interrupt_flag(const std::atomic<bool>* flag) { g_interrupt.store(flag); }

bool interrupt_requested() {
  const std::atomic<bool>* f = g_interrupt.load();
  return f && f->load(std::memory_order_relaxed);
}

void check_interrupt(const std::string& where) {
  if (interrupt_requested()) throw Interrupted(where, 0, "interrupted");
}

std::string describe_path_type(const std::string& path) {
  struct stat st{};
  if (::stat(path.c_str(), &st) != 0) return "missing";
  return type_of(st);
}

InputFile::InputFile(const std::string& path, const std::string& what) : path_(path) {
  struct stat st{};
  if (path.empty() || what.empty()) throw Error("an empty path names no " + what);
  if (::stat(path.c_str(), &st) != 0) throw Error(path, 0, "cannot open file: " + errno_text(errno));
  const std::string a_what = (std::string("AEIOUaeiou").find(what[0]) != std::string::npos ? "an " : "a ") + what;
  if (!S_ISREG(st.st_mode)) throw Error(path, 0, "is " + type_of(st) + ", not " + a_what);
  // O_NONBLOCK: should the path have become a FIFO since the stat, opening does not wait for a writer.
  Fd f;
  do f.fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NOCTTY | O_NONBLOCK);
  while (f.fd < 0 && errno == EINTR);
  if (f.fd < 0) throw Error(path, 0, "cannot open file: " + errno_text(errno));
  if (::fstat(f.fd, &st) != 0 || !S_ISREG(st.st_mode)) throw Error(path, 0, "is " + type_of(st) + ", not " + a_what);
  size_ = static_cast<std::uint64_t>(st.st_size);
  fd_ = f.release();
}

InputFile::~InputFile() {
  if (fd_ >= 0) ::close(fd_);
}

bool InputFile::read_at(std::uint64_t offset, void* out, std::size_t n) const {
  auto* p = static_cast<char*>(out);
  while (n > 0) {
    const ssize_t got = ::pread(fd_, p, n, static_cast<off_t>(offset));
    if (got < 0 && errno == EINTR) continue;
    if (got < 0) throw Error(path_, 0, "read error: " + errno_text(errno));
    if (got == 0) return false;
    p += got;
    offset += static_cast<std::uint64_t>(got);
    n -= static_cast<std::size_t>(got);
  }
  return true;
}

std::string read_input_file(const std::string& path, const std::string& what) {
  const InputFile f(path, what);
  const std::uint64_t size = f.size();
  // Small files are not checked here: the loader's own estimate of the scene (always
  // larger, and a clearer message) follows at once. Large ones and growing ones are.
  constexpr std::uint64_t kUncheckedBytes = std::uint64_t{16} << 20;
  if (size > kUncheckedBytes) require_memory(size, "reading this " + what + " (" + format_bytes(size) + ")", path);
  std::string data;
  reserve_filled(data, static_cast<std::size_t>(size));  // a large file's copy faults in by 2 MiB, at once
  data.resize(static_cast<std::size_t>(size));
  std::size_t done = 0;
  constexpr std::size_t kChunk = std::size_t{8} << 20;
  for (;;) {
    check_interrupt(path);
    if (done == data.size()) {
      // Everything stat promised has arrived: probe for more before growing the
      // buffer (growing doubles it, zero-filled, and copies what was read).
      char probe;
      const ssize_t p = ::read(f.fd(), &probe, 1);
      if (p < 0 && errno == EINTR) continue;
      if (p < 0) throw Error(path, 0, "read error: " + errno_text(errno));
      if (p == 0) break;
      // A file that grew, or one whose size stat cannot tell (/proc).
      const std::size_t grown = data.size() < 4096 ? 4096 : data.size() * 2;
      if (grown > kUncheckedBytes) require_memory(grown, "reading this " + what, path);
      data.resize(grown);
      data[done++] = probe;
      continue;
    }
    const ssize_t n = ::read(f.fd(), data.data() + done, std::min(kChunk, data.size() - done));
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) throw Error(path, 0, "read error: " + errno_text(errno));
    if (n == 0) break;
    done += static_cast<std::size_t>(n);
  }
  data.resize(done);
  return data;
}

void write_file_atomic(const std::string& path, std::string_view data) {
  if (path.empty()) throw Error("an empty path names no output file");
  struct stat st{};
  const bool exists = ::stat(path.c_str(), &st) == 0;  // follows links, /proc's magic ones (/dev/stdout) too
  if (exists && S_ISDIR(st.st_mode)) throw Error(path, 0, "cannot write: it is a folder");
  if (exists && S_ISBLK(st.st_mode)) throw Error(path, 0, "cannot write: it is a block device; refusing to overwrite it");
  if (exists && !S_ISREG(st.st_mode)) {  // a character device, a FIFO or a socket: written, never replaced
    write_direct(path, data);
    return;
  }
  // The file to replace: where the links end (the links themselves stay). A dangling
  // link names the file to create.
  std::string target = resolve_links(path);
  if (exists) {
    if (char* real = ::realpath(target.c_str(), nullptr)) {
      target = real;
      std::free(real);
    }
  }
  const fs::path t(target);
  const fs::path dir = t.has_parent_path() ? t.parent_path() : fs::path(".");
  std::string tmp;
  Fd f;
  for (int attempt = 0; attempt < 100 && f.fd < 0; ++attempt) {
    tmp = (dir / ("." + t.filename().string() + "." + random_suffix() + ".tmp")).string();
    f.fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC | O_NOCTTY, 0666);
    if (f.fd < 0 && errno != EEXIST && errno != EINTR)
      throw Error(path, 0, "cannot create a temporary file in " + dir.string() + ": " + errno_text(errno));
  }
  if (f.fd < 0) throw Error(path, 0, "cannot create a temporary file in " + dir.string());
  auto fail = [&](const std::string& what, int e) {
    if (f.fd >= 0) ::close(f.release());
    ::unlink(tmp.c_str());
    throw Error(path, 0, what + ": " + errno_text(e));
  };
  if (exists) (void)::fchmod(f.fd, st.st_mode & 07777);  // keep the replaced file's permissions
  if (const int e = write_all(f.fd, data)) fail("write failed", e);
  if (::fsync(f.fd) != 0 && errno != EINVAL && errno != EROFS) fail("write failed (fsync)", errno);
  if (::close(f.release()) != 0) fail("write failed (close)", errno);
  if (::rename(tmp.c_str(), target.c_str()) != 0) fail("cannot move the finished file into place", errno);
}

bool same_file(const std::string& a, const std::string& b) {
  if (a.empty() || b.empty()) return false;
  struct stat sa{}, sb{};
  if (::stat(a.c_str(), &sa) == 0 && ::stat(b.c_str(), &sb) == 0) return sa.st_dev == sb.st_dev && sa.st_ino == sb.st_ino;
  std::error_code ea, eb;
  const fs::path ca = fs::weakly_canonical(a, ea), cb = fs::weakly_canonical(b, eb);
  return !ea && !eb && ca == cb;
}

void check_stdout() {
  std::cout.flush();
  const bool bad = std::cout.fail() || std::fflush(stdout) != 0 || std::ferror(stdout);
  if (bad) {
    const int e = errno;
    throw Error(std::string("cannot write to standard output") + (e ? std::string(": ") + std::strerror(e) : ""));
  }
}

}  // namespace atracer
