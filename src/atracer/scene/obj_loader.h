#pragma once
/// \file Wavefront OBJ (+ MTL) loading: positions and faces by the fast path
/// (obj_text.h) or tinyobjloader, materials by tinyobjloader.
#include <optional>
#include <string>
#include <vector>

#include "atracer/scene/frame_files.h"
#include "atracer/scene/scene.h"
#include "atracer/scene/streamed_frames.h"

namespace atracer {

/// Loads an animation given as one OBJ file per frame. Frame 0 defines the
/// materials. A later frame with other vertices, faces, texture coordinates
/// or normals than the frame before it has a topology of its own
/// (Scene::topologies: the structure is rebuilt there, rebuild reason
/// "topology"); its `usemtl` names pick frame 0's materials (an unknown name:
/// the default material, with a warning). Handles the obsolete `fo` face
/// keyword as `f`, and splits every polygon by a fixed fan (0, k, k+1) so
/// that topology never depends on vertex positions. A missing .mtl or
/// texture is a warning in Scene::warnings.
///
/// Each file is read by the fast path (obj_text.h: in parallel, the numbers
/// as tinyobjloader reads them) where it applies, else by tinyobjloader
/// after the loader's own checks; ObjReader::tinyobjloader always takes
/// the second (the tests compare the two).
enum class ObjReader { fast, tinyobjloader };
///
/// `loading`: the frames stored at load (their topologies compared), or
/// streamed (StreamedFrames: each read when the animation reaches it, the
/// next while the current one renders; every frame must then have frame
/// 0's topology, and a later frame's warnings are not reported), or
/// (automatic) stored where they fit in memory together, streamed where only
/// three do.
Scene load_obj_sequence(const std::vector<std::string>& files, ObjReader reader = ObjReader::fast,
                        FrameLoading loading = FrameLoading::automatic);

}  // namespace atracer
