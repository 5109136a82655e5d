#pragma once
/// \file Wavefront OBJ (+ MTL) loading through tinyobjloader.
#include <string>
#include <vector>

#include "atracer/scene/scene.h"

namespace atracer {

/// Loads an animation given as one OBJ file per frame. Frame 0 defines the
/// topology, materials and texture coordinates; every later frame must have
/// the same vertex count and the same faces, or Error names that frame.
/// Handles the obsolete `fo` face keyword as `f`, and splits every polygon by
/// a fixed fan (0, k, k+1) so that topology never depends on vertex positions.
/// A missing .mtl or texture is a warning in Scene::warnings.
Scene load_obj_sequence(const std::vector<std::string>& files);

/// Expands a frame specification into an ordered list of files: a single file,
/// a directory (its *.obj files, sorted), a glob (`dir/frame_*.obj`), or a
/// printf-style pattern (`dir/frame_%02d.obj`, numbered from 0 or 1 until the
/// first gap). Throws Error when nothing matches.
std::vector<std::string> expand_frame_files(const std::string& spec, const std::string& extension = ".obj");

}  // namespace atracer
