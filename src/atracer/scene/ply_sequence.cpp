// A PLY frame sequence (ply_loader.h's load_ply_sequence): frame 0 read
// whole, each later frame's positions and normals taken where its
// triangles are frame 0's, stored or streamed (streamed_frames.h).
#include <cstdint>
#include <memory>
#include <utility>

#include "atracer/scene/ply_loader.h"
#include "atracer/util/error.h"
#include "atracer/util/memory.h"

namespace atracer {
namespace {

/// What every frame must share with frame 0.
struct Head {
  std::size_t vertices = 0;
  std::vector<std::uint32_t> indices;
  bool normals = false;
};

/// A later frame of the sequence: its file's positions and normals, where
/// its vertices and faces are frame 0's (`head`).
StreamedFrames::Frame read_frame(const std::string& file, PlyReader reader, const Head& head) {
  const Scene s = load_ply(file, reader);
  if (s.vertex_count != head.vertices || s.indices != head.indices)
    throw Error(file, 0,
                "this frame has " + std::to_string(s.vertex_count) + " vertices and " + std::to_string(s.triangle_count()) +
                    " triangles, not the first frame's " + std::to_string(head.vertices) + " and " +
                    std::to_string(head.indices.size() / 3) + " in the same order: a PLY sequence keeps the first frame's faces");
  if ((s.frames->normal_count() != 0) != head.normals)
    throw Error(file, 0, std::string("this frame ") + (head.normals ? "has no" : "has") + " vertex normals (nx ny nz), unlike the first frame");
  StreamedFrames::Frame f;
  s.frames->positions(0, f.positions);
  s.frames->normals(0, f.normals);
  return f;
}

}  // namespace

Scene load_ply_sequence(const std::vector<std::string>& files, PlyReader reader, FrameLoading loading) {
  if (files.empty()) throw Error("PLY sequence: no files given");
  Scene scene = load_ply(files.front(), reader);
  if (files.size() == 1) return scene;
  const std::size_t vertices = scene.vertex_count, triangles = scene.triangle_count();
  const bool stream =
      stream_frames(loading, scene_memory_estimate(vertices, triangles, files.size()), scene_memory_estimate(vertices, triangles, 3),
                    std::to_string(files.size()) + " frames of " + std::to_string(vertices) + " vertices and " +
                        std::to_string(triangles) + " triangles",
                    files.front());
  StreamedFrames::Frame f0;
  scene.frames->positions(0, f0.positions);
  scene.frames->normals(0, f0.normals);
  const std::size_t normal_count = scene.frames->normal_count();
  if (stream) {
    // The reader keeps frame 0 (read again only after a jump back to it)
    // and its triangles, to check each frame against.
    auto head = std::make_shared<const Head>(Head{vertices, scene.indices, normal_count != 0});
    auto first = std::make_shared<const StreamedFrames::Frame>(f0);
    scene.frames = std::make_shared<StreamedFrames>(files.size(), normal_count, std::move(f0), [files, reader, head, first](std::size_t k) {
      return k == 0 ? *first : read_frame(files[k], reader, *head);
    });
    return scene;
  }
  const Head head{vertices, scene.indices, normal_count != 0};
  std::vector<std::vector<Vec3>> frames, normals;
  frames.reserve(files.size());
  frames.push_back(std::move(f0.positions));
  if (normal_count) normals.push_back(std::move(f0.normals));
  for (std::size_t k = 1; k < files.size(); ++k) {
    StreamedFrames::Frame f = read_frame(files[k], reader, head);
    frames.push_back(std::move(f.positions));
    if (normal_count) normals.push_back(std::move(f.normals));
  }
  scene.frames = std::make_shared<StoredFrames>(std::move(frames), std::move(normals));
  return scene;
}

}  // namespace atracer
