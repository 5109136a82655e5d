#pragma once
/// \file Stanford PLY (ASCII, binary little- and big-endian): vertex x y z and
/// face vertex_indices (or vertex_index) lists, split by a fixed fan; other
/// elements and properties are read past. Errors name the file and the line
/// (header and ASCII body) or the byte offset (binary body).
#include <string>

#include "atracer/scene/scene.h"

namespace atracer {

Scene load_ply(const std::string& path);

}  // namespace atracer
