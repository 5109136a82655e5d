#pragma once
/// \file Frame sequences read as the animation reaches them (issue 46): an
/// OBJ or PLY sequence whose frames stream holds at most three in memory
/// (the one handed over, the next being read, and the caller's copy), and
/// reads frame k + 1 on a thread of its own while frame k renders.
#include <cstdint>
#include <functional>
#include <future>
#include <mutex>
#include <vector>

#include "atracer/scene/scene.h"

namespace atracer {

/// How a sequence's frames are held: all read at load (stored), read as
/// they are reached (streamed), or stored where they fit in memory together
/// and streamed where only a few do (automatic, the default).
enum class FrameLoading { automatic, stored, streamed };

/// Whether a sequence streams: `loading`, and for automatic whether all its
/// frames (`all_bytes`, scene_memory_estimate) fit in available_memory().
/// Throws require_memory's Error (naming `what` and `where`) where even
/// what it holds then (`streamed_bytes`, or all_bytes when stored) does not.
bool stream_frames(FrameLoading loading, std::uint64_t all_bytes, std::uint64_t streamed_bytes, const std::string& what,
                   const std::string& where);

/// Frames read from their files by `read(k)` (which checks the frame and
/// throws Error naming its file) when first asked for. Handing over frame k
/// (positions(k)) starts the read of frame k + s on a thread of its own,
/// s the step from the frame handed over before (1 after a step back; a
/// step of 1 wraps to frame 0 after the last), so a caller that goes through the frames
/// in order waits only for what rendering did not hide. The frame handed
/// over last stays until another is asked for (its normals() after its
/// positions() read nothing). A read's Error reaches the caller that asks
/// for that frame; a prefetch nobody asks for is dropped. Thread-safe.
class StreamedFrames final : public FrameSource {
 public:
  struct Frame {
    std::vector<Vec3> positions, normals;
  };
  using Reader = std::function<Frame(std::size_t)>;
  /// `count` frames of `normal_count` normals each (0: none), frame 0 given.
  StreamedFrames(std::size_t count, std::size_t normal_count, Frame first, Reader read);
  StreamedFrames(const StreamedFrames&) = delete;
  StreamedFrames& operator=(const StreamedFrames&) = delete;
  ~StreamedFrames() override;

  std::size_t frame_count() const override { return count_; }
  void positions(std::size_t frame, std::vector<Vec3>& out) const override;
  std::size_t normal_count() const override { return normal_count_; }
  void normals(std::size_t frame, std::vector<Vec3>& out) const override;
  /// Frames read on the caller's thread because no prefetch had them (not
  /// counting frame 0 at load): 0 for a caller going through them in order.
  std::size_t misses() const;

 private:
  /// Frame k, as the last handed over (under mutex_); `prefetch`: start
  /// reading the next.
  const Frame& get(std::size_t k, bool prefetch) const;

  std::size_t count_, normal_count_;
  Reader read_;
  mutable std::mutex mutex_;
  mutable Frame current_;
  mutable std::size_t current_frame_ = 0;
  mutable std::future<Frame> next_;
  mutable std::size_t next_frame_ = 0;
  mutable std::size_t misses_ = 0;
  mutable std::size_t stride_ = 1;  ///< The last step between frames handed over.
};

}  // namespace atracer
