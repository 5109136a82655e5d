// Frame sequences read as the animation reaches them (streamed_frames.h).
#include "atracer/scene/streamed_frames.h"

#include <system_error>
#include <utility>

#include "atracer/util/error.h"
#include "atracer/util/memory.h"

namespace atracer {

bool stream_frames(FrameLoading loading, std::uint64_t all_bytes, std::uint64_t streamed_bytes, const std::string& what,
                   const std::string& where) {
  if (loading == FrameLoading::streamed) {
    require_memory(streamed_bytes, what + " (streamed)", where);
    return true;
  }
  if (loading == FrameLoading::automatic && all_bytes > available_memory() && streamed_bytes <= available_memory()) return true;
  require_memory(all_bytes, what, where);
  return false;
}

StreamedFrames::StreamedFrames(std::size_t count, std::size_t normal_count, Frame first, Reader read)
    : count_(count), normal_count_(normal_count), read_(std::move(read)), current_(std::move(first)) {
  ATRACER_CHECK(count_ > 0, "a streamed sequence has frames");
}

StreamedFrames::~StreamedFrames() {
  if (next_.valid()) next_.wait();  // (a prefetch's error dies with it)
}

const StreamedFrames::Frame& StreamedFrames::get(std::size_t k, bool prefetch) const {
  ATRACER_CHECK(k < count_, "frame out of range");
  if (k != current_frame_) {
    stride_ = k > current_frame_ ? k - current_frame_ : 1;  // a jump back (a loop): from there on in order
    if (next_.valid() && next_frame_ == k) {
      Frame f = next_.get();  // rethrows the read's Error
      current_ = std::move(f);
    } else {
      if (next_.valid()) next_.wait();  // another frame's prefetch: dropped
      next_ = {};
      ++misses_;
      Frame f = read_(k);
      current_ = std::move(f);
    }
    current_frame_ = k;
  }
  // The next frame the caller will want: as many on as the last step (a
  // render farm's rank takes every n-th), after the last the first again.
  const bool wraps = k + stride_ >= count_;
  const std::size_t after = wraps ? 0 : k + stride_;
  if (prefetch && count_ > 1 && !next_.valid() && (!wraps || stride_ == 1)) {
    try {
      next_ = std::async(std::launch::async, [this, after] { return read_(after); });
      next_frame_ = after;
    } catch (const std::system_error&) {
      next_ = {};  // no thread to spare: the next frame is read when it is asked for
    }
  }
  return current_;
}

void StreamedFrames::positions(std::size_t frame, std::vector<Vec3>& out) const {
  const std::lock_guard<std::mutex> lock(mutex_);
  out = get(frame, true).positions;
}

void StreamedFrames::normals(std::size_t frame, std::vector<Vec3>& out) const {
  const std::lock_guard<std::mutex> lock(mutex_);
  if (normal_count_ == 0) {
    out.clear();
    return;
  }
  out = get(frame, false).normals;
}

std::size_t StreamedFrames::misses() const {
  const std::lock_guard<std::mutex> lock(mutex_);
  return misses_;
}

}  // namespace atracer
