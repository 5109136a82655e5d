#pragma once
/// \file The files of a frame sequence: a printf pattern (frame_%02d.obj), a
/// glob, a folder or one file, in natural order.
#include <optional>
#include <string>
#include <vector>

namespace atracer {

/// A frame-numbered file name: PREFIX, one integer conversion (%d, %Nd or
/// %0Nd, N < 100), SUFFIX. Formatted here, never by printf.
struct FramePattern {
  std::string prefix, suffix;
  unsigned width = 0;
  bool zero_pad = false;
  /// The pattern in spec, or nullopt when spec holds no '%', more than one,
  /// or one that is not such a conversion (then spec is a literal name).
  static std::optional<FramePattern> parse(const std::string& spec);
  std::string name(std::size_t frame) const;
};

/// Expands a frame specification into an ordered list of files: a single file,
/// a directory (its *.obj files, sorted), a glob (`dir/frame_*.obj`), or a
/// frame pattern (`dir/frame_%02d.obj`, see FramePattern; numbered from 0 or
/// 1 until the first gap; a file whose name is the pattern itself is that
/// file). Throws Error when nothing matches, or when a single path names
/// something other than a regular file.
std::vector<std::string> expand_frame_files(const std::string& spec, const std::string& extension = ".obj");

}  // namespace atracer
