#pragma once
/// \file Stanford PLY (ASCII, binary little- and big-endian): vertex x y z and
/// face vertex_indices (or vertex_index) lists, split by a fixed fan; other
/// elements and properties are read past. Errors name the file and the line
/// (header and ASCII body) or the byte offset (binary body).
#include <string>

#include "atracer/scene/scene.h"

namespace atracer {

/// Binary elements of the common layouts (vertices of scalars with float
/// x y z, faces of one uchar-counted int or uint list) are read by a fast
/// path straight from the bytes; anything else, and any element holding
/// something wrong, by the generic reader, which names what is wrong.
/// PlyReader::generic reads every element so (the tests compare the two).
enum class PlyReader { fast, generic };
Scene load_ply(const std::string& path, PlyReader reader = PlyReader::fast);

}  // namespace atracer
