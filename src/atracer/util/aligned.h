#pragma once
/// \file std::vector with over-aligned storage (node arrays start on a cache line).
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <new>
#include <type_traits>
#include <utility>
#include <vector>

#include <sys/mman.h>
#include <unistd.h>

namespace atracer {

/// Advises the 2 MiB-aligned pages inside [p, p + bytes) as transparent huge
/// pages (MADV_HUGEPAGE; where the system allows them only when asked, as
/// Debian's default "madvise" mode does). A block as large as a loaded
/// mesh's arrays then faults in 2 MiB at a time, not 4 KiB: on the 2-core VM
/// a fresh 256 MB array took 910-990 ms to zero-fill in 4 KiB faults and
/// 56-60 ms in huge ones. Blocks under kHugeBlock (2 MiB) are left alone.
inline constexpr std::size_t kHugePage = std::size_t{2} << 20;   ///< A transparent huge page.
inline constexpr std::size_t kHugeBlock = std::size_t{2} << 20;  ///< The smallest block advised.

/// The alignment of a fresh block of `bytes` that is to be advised: a huge
/// page's from kHugeBlock on (so that every page of it can be huge), else a
/// cache line's.
constexpr std::size_t huge_block_alignment(std::size_t bytes) { return bytes >= kHugeBlock ? kHugePage : 64; }

inline void advise_huge_pages(const void* p, std::size_t bytes) noexcept {
  if (bytes < kHugeBlock) return;
  const auto at = reinterpret_cast<std::uintptr_t>(p);
  const std::size_t lead = (kHugePage - at % kHugePage) % kHugePage;          // to the first boundary
  const std::size_t span = ((at + bytes) & ~(kHugePage - 1)) - at;            // to the last
  char* const base = static_cast<char*>(const_cast<void*>(p));                // NOLINT(cppcoreguidelines-pro-type-const-cast): madvise's signature
  if (span > lead) ::madvise(base + lead, span - lead, MADV_HUGEPAGE);  // advice: its failure changes nothing
}

/// Faults in the pages of [p, p + bytes), written to next, in one call
/// (MADV_POPULATE_WRITE, Linux 5.14 on; elsewhere nothing) rather than a
/// fault at each page as they are first written: on the 2-core VM a fresh
/// 77 MB huge-page array was ready in 6.0-6.5 ms against 8.4-8.7 ms faulted
/// by its resize, a 19 MB one (whose unaligned ends are 4 KiB pages) in
/// 2.0 against 6.2 ms. Blocks under kHugeBlock are left alone.
inline void prefault(void* p, std::size_t bytes) noexcept {
#ifdef MADV_POPULATE_WRITE
  if (bytes < kHugeBlock) return;
  static const auto page = static_cast<std::uintptr_t>(::sysconf(_SC_PAGESIZE));  // madvise takes whole pages
  const auto at = reinterpret_cast<std::uintptr_t>(p);
  const std::uintptr_t lo = at & ~(page - 1), hi = (at + bytes + page - 1) & ~(page - 1);
  ::madvise(reinterpret_cast<void*>(lo), hi - lo, MADV_POPULATE_WRITE);  // NOLINT(performance-no-int-to-ptr): madvise's signature; advice: its failure changes nothing
#else
  (void)p;
  (void)bytes;
#endif
}

/// Room for `capacity` elements in v, its fresh block advised as huge pages
/// (advise_huge_pages) before anything touches it, and its elements up to
/// `filled` (those the caller's resize writes next) faulted in (prefault).
template <class Vector>
void reserve_advised(Vector& v, std::size_t capacity, std::size_t filled) {
  using T = typename Vector::value_type;
  const std::size_t had = v.size();
  v.reserve(capacity);
  advise_huge_pages(v.data(), v.capacity() * sizeof(T));
  if (filled > had) prefault(v.data() + had, (filled - had) * sizeof(T));
}

/// Room for n elements in v (a std::vector or std::string that grows to n
/// next, or may), advised as huge pages (reserve_advised, nothing faulted
/// in: a builder reserves for the largest tree, and faulting that in took
/// the dragon's build at 1M triangles from 107 to 197 MB).
template <class Vector>
void reserve_huge(Vector& v, std::size_t n) {
  if (n > v.capacity()) reserve_advised(v, n, 0);
}

/// Room for n elements in v that the caller's resize fills next (a loader's
/// arrays), advised and faulted in (reserve_advised).
template <class Vector>
void reserve_filled(Vector& v, std::size_t n) {
  if (n > v.capacity()) reserve_advised(v, n, n);
}

/// Room for n elements in v, and an eighth more where it must grow: arrays
/// a build sizes by its tree (packs by leaves, wide nodes by binary nodes)
/// were reserved exactly, so the first frame whose tree was a few nodes
/// larger than every earlier one's reallocated, zeroed and faulted in the
/// whole array again (60 MB of packs at 1.6M triangles: that frame's build
/// took 636-700 ms against 480 for the frames around it). A fresh block is
/// advised as huge pages (reserve_huge).
template <class Vector>
void reserve_growing(Vector& v, std::size_t n) {
  if (n > v.capacity()) reserve_advised(v, n + n / 8, 0);
}

/// The bytes a fresh block of `bytes` takes: from kHugeBlock on, whole huge
/// pages, so that its last page can be huge too (a block that ended inside a
/// huge page left its last up to 2 MiB to 4 KiB faults, up to 512 of them,
/// each dear on a VM: the 1M-triangle dragon's first bvh8 build took 8,671
/// faults, most of them at such ends).
constexpr std::size_t huge_block_bytes(std::size_t bytes) {
  return bytes >= kHugeBlock ? (bytes + kHugePage - 1) & ~(kHugePage - 1) : bytes;
}

/// The allocator of AlignedVector: blocks `Align`-aligned (a cache line's by
/// default, so node arrays start on one); a block of kHugeBlock or more
/// starts on a huge page, takes whole huge pages (huge_block_bytes) and is
/// advised as huge pages (advise_huge_pages) before the vector moves
/// anything into it, which reserve_huge cannot do for a vector that grows by
/// doubling by itself (a loader's per-chunk arrays), and which lets every
/// page of it be huge.
template <class T, std::size_t Align = 64>
struct AlignedAllocator {
  using value_type = T;
  AlignedAllocator() = default;
  template <class U>
  AlignedAllocator(const AlignedAllocator<U, Align>&) noexcept {}  // NOLINT(google-explicit-constructor)
  template <class U>
  struct rebind { using other = AlignedAllocator<U, Align>; };
  T* allocate(std::size_t n) {
    const std::size_t bytes = huge_block_bytes(n * sizeof(T));
    void* p = ::operator new(bytes, std::align_val_t{align_for(n)});
    advise_huge_pages(p, bytes);
    return static_cast<T*>(p);
  }
  void deallocate(T* p, std::size_t n) noexcept { ::operator delete(p, std::align_val_t{align_for(n)}); }
  template <class U>
  bool operator==(const AlignedAllocator<U, Align>&) const noexcept { return true; }

 private:
  static std::size_t align_for(std::size_t n) { return std::max(Align, huge_block_alignment(n * sizeof(T))); }
};

/// std::vector with over-aligned storage whose large blocks are whole huge
/// pages (AlignedAllocator): node arrays, and every array a build or a
/// loader fills by the megabyte, reserved or grown by itself.
template <class T, std::size_t Align = 64>
using AlignedVector = std::vector<T, AlignedAllocator<T, Align>>;

/// AlignedAllocator whose construction without a value default-initialises:
/// a resize of plain data leaves the new elements unwritten (no zeroing).
/// For arrays whose user writes every byte of an element before anything
/// reads it, and whose zeroing was a serial pass: bvh8's encoding was the
/// zeroing of its triangle packs (58 MB at 1.6M triangles), which the
/// parallel pack fill then overwrote.
template <class T, std::size_t Align = 64>
struct UninitAllocator : AlignedAllocator<T, Align> {
  UninitAllocator() = default;
  template <class U>
  UninitAllocator(const UninitAllocator<U, Align>&) noexcept {}  // NOLINT(google-explicit-constructor)
  template <class U>
  struct rebind { using other = UninitAllocator<U, Align>; };
  template <class U>
  void construct(U* p) noexcept(std::is_nothrow_default_constructible_v<U>) {
    ::new (static_cast<void*>(p)) U;  // default-initialisation: nothing written for plain data
  }
  template <class U, class... Args>
  void construct(U* p, Args&&... args) noexcept(std::is_nothrow_constructible_v<U, Args...>) {
    ::new (static_cast<void*>(p)) U(std::forward<Args>(args)...);
  }
};

/// An AlignedVector whose resize leaves plain data unwritten (UninitAllocator).
template <class T, std::size_t Align = 64>
using UninitVector = std::vector<T, UninitAllocator<T, Align>>;

/// Working memory for plain data that its user writes before it reads: 64-byte
/// aligned, grown (never shrunk) without being zeroed, and, from kHugeBlock
/// on, whole transparent huge pages (huge_block_bytes), advised. An AlignedVector<std::byte> zeroed
/// every byte on growing: a build's first frame of 1.9M triangles spent 18%
/// of its time in that memset and 15% in the page faults under it.
class ScratchBytes {
 public:
  ScratchBytes() = default;
  ScratchBytes(const ScratchBytes&) = delete;
  ScratchBytes& operator=(const ScratchBytes&) = delete;
  ScratchBytes(ScratchBytes&& o) noexcept : data_(o.data_), size_(o.size_), align_(o.align_) {
    o.data_ = nullptr;
    o.size_ = 0;
  }
  ScratchBytes& operator=(ScratchBytes&& o) noexcept {
    if (this != &o) {
      release();
      data_ = o.data_;
      size_ = o.size_;
      align_ = o.align_;
      o.data_ = nullptr;
      o.size_ = 0;
    }
    return *this;
  }
  ~ScratchBytes() { release(); }
  /// At least `bytes` of room (the old contents are not kept when it grows).
  std::byte* room(std::size_t bytes) {
    if (bytes > size_) {
      release();
      align_ = huge_block_alignment(bytes);
      bytes = huge_block_bytes(bytes);
      data_ = static_cast<std::byte*>(::operator new(bytes, std::align_val_t{align_}));
      size_ = bytes;
      advise_huge_pages(data_, bytes);
    }
    return data_;
  }
  std::size_t size() const { return size_; }
  /// What the last room() gave (null before any).
  std::byte* data() const { return data_; }

 private:
  void release() noexcept {
    if (data_) ::operator delete(data_, std::align_val_t{align_});
    data_ = nullptr;
    size_ = 0;
  }
  std::byte* data_ = nullptr;
  std::size_t size_ = 0;
  std::size_t align_ = 64;
};

}  // namespace atracer
