#pragma once
/// \file Stanford PLY (ASCII, binary little- and big-endian): vertex x y z and
/// face vertex_indices (or vertex_index) lists, split by a fixed fan; other
/// elements and properties are read past. Errors name the file and the line
/// (header and ASCII body) or the byte offset (binary body).
#include <string>
#include <vector>

#include "atracer/scene/scene.h"
#include "atracer/scene/streamed_frames.h"

namespace atracer {

/// Binary elements of the common layouts (vertices of scalars with float
/// x y z, faces of one uchar-counted int or uint list) are read by a fast
/// path straight from the bytes; anything else, and any element holding
/// something wrong, by the generic reader, which names what is wrong.
/// PlyReader::generic reads every element so (the tests compare the two).
enum class PlyReader { fast, generic };
Scene load_ply(const std::string& path, PlyReader reader = PlyReader::fast);

/// An animation given as one PLY file per frame (a frame pattern or glob,
/// frame_files.h): frame 0 as load_ply reads it; every later frame must have
/// its vertex count, faces (in the same order) and whether it has normals,
/// else an Error names that frame's file. `loading`: stored, streamed or
/// automatic, as load_obj_sequence's.
Scene load_ply_sequence(const std::vector<std::string>& files, PlyReader reader = PlyReader::fast,
                        FrameLoading loading = FrameLoading::automatic);

}  // namespace atracer
