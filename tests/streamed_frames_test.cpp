// OBJ and PLY sequences whose frames stream (issue 46, streamed_frames.h):
// each frame read when the animation reaches it and the next one while the
// current renders. Streamed frames equal stored ones (positions, normals),
// a caller going in order never waits on a read of its own, a read's error
// reaches the one who asks for that frame, a frame with another topology
// is an Error naming its file, frames too many for memory stream by
// themselves, PLY patterns load as sequences, and the CLI renders the same
// images either way.
#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "atracer/scene/catalog.h"
#include "atracer/scene/obj_loader.h"
#include "atracer/scene/ply_loader.h"
#include "atracer/scene/streamed_frames.h"
#include "atracer/util/error.h"
#include "atracer/util/memory.h"
#include "test_util.h"

namespace atracer::test {
namespace {

StreamedFrames::Frame numbered(std::size_t k) {
  const auto x = static_cast<float>(k);
  return {{{x, x, x}, {x, 1, 2}}, {{0, 0, 1}, {0, x, 1}}};
}

TEST(StreamedFrames, InOrderEveryFrameIsPrefetchedAndAJumpReadsItsOwn) {
  std::atomic<int> reads{0};
  StreamedFrames frames(6, 2, numbered(0), [&](std::size_t k) {
    ++reads;
    return numbered(k);
  });
  std::vector<Vec3> p, n;
  for (std::size_t k = 0; k < 6; ++k) {
    frames.positions(k, p);
    frames.normals(k, n);
    ASSERT_EQ(p.size(), 2u);
    EXPECT_EQ(p[0].x, static_cast<float>(k));
    EXPECT_EQ(n[1].y, static_cast<float>(k));
  }
  EXPECT_EQ(frames.misses(), 0u) << "in order, each frame was read while the one before was handed over";
  frames.positions(2, p);  // a jump back: read on the caller's thread
  EXPECT_EQ(p[0].x, 2.0f);
  EXPECT_EQ(frames.misses(), 1u);
  frames.positions(3, p);  // and the next is prefetched again
  EXPECT_EQ(frames.misses(), 1u);
  EXPECT_EQ(p[0].x, 3.0f);
  // Every second frame (a render farm's rank of two): 1 and 3 read as they
  // are asked for (the step is not known before), then 5 and 7 prefetched.
  StreamedFrames strided(8, 0, numbered(0), [&](std::size_t k) { return numbered(k); });
  for (const std::size_t k : {1u, 3u, 5u, 7u}) {
    strided.positions(k, p);
    EXPECT_EQ(p[0].x, static_cast<float>(k));
    if (k == 3) {
      EXPECT_EQ(strided.misses(), 2u);
    }
  }
  EXPECT_EQ(strided.misses(), 2u) << "5 and 7 were read while the frame before them was handed over";
}

TEST(StreamedFrames, AReadsErrorReachesWhoeverAsksForThatFrame) {
  StreamedFrames frames(4, 0, numbered(0), [](std::size_t k) {
    if (k == 2) throw Error("f2.obj", 7, "broken");
    return numbered(k);
  });
  std::vector<Vec3> p;
  frames.positions(0, p);
  frames.positions(1, p);  // starts frame 2's read, which fails: nobody has asked yet
  EXPECT_EQ(p[0].x, 1.0f);
  try {
    frames.positions(2, p);
    FAIL() << "frame 2 cannot be read";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("f2.obj:7"), std::string::npos) << e.what();
  }
  frames.positions(3, p);
  EXPECT_EQ(p[0].x, 3.0f) << "the frames after it still load";
}

/// Frame k of a small mesh that waves: a grid of quads (normals per vertex
/// when `normals`), its faces the same in every frame unless `extra`.
std::string obj_frame(std::size_t k, bool normals, bool extra = false) {
  std::ostringstream s;
  constexpr int kN = 6;
  for (int j = 0; j < kN; ++j)
    for (int i = 0; i < kN; ++i) s << "v " << i << " " << j << " " << 0.1 * static_cast<double>(k) * (i % 3) << "\n";
  if (normals)
    for (int v = 0; v < kN * kN; ++v) s << "vn 0 " << 0.01 * static_cast<double>(k) << " 1\n";
  for (int j = 0; j + 1 < kN; ++j)
    for (int i = 0; i + 1 < kN; ++i) {
      const int a = j * kN + i + 1, b = a + 1, c = a + kN + 1, d = a + kN;
      if (normals) s << "f " << a << "//" << a << " " << b << "//" << b << " " << c << "//" << c << " " << d << "//" << d << "\n";
      else s << "f " << a << " " << b << " " << c << " " << d << "\n";
    }
  if (extra) s << "f 1 2 8\n";
  return s.str();
}

std::vector<std::string> write_obj_frames(const std::string& dir, std::size_t count, bool normals, std::size_t odd = ~std::size_t{0}) {
  std::vector<std::string> files;
  for (std::size_t k = 0; k < count; ++k) {
    files.push_back(dir + "/f_" + std::to_string(k) + ".obj");
    write_text(files.back(), obj_frame(k, normals, k == odd));
  }
  return files;
}

void expect_same_frames(const Scene& a, const Scene& b) {
  ASSERT_EQ(a.frame_count(), b.frame_count());
  EXPECT_EQ(a.indices, b.indices);
  EXPECT_EQ(a.normal_indices, b.normal_indices);
  EXPECT_EQ(a.frames->normal_count(), b.frames->normal_count());
  std::vector<Vec3> pa, pb, na, nb;
  for (std::size_t k = 0; k < a.frame_count(); ++k) {
    a.frames->positions(k, pa);
    b.frames->positions(k, pb);
    a.frames->normals(k, na);
    b.frames->normals(k, nb);
    ASSERT_EQ(pa.size(), pb.size()) << k;
    ASSERT_EQ(na.size(), nb.size()) << k;
    for (std::size_t i = 0; i < pa.size(); ++i) ASSERT_TRUE(pa[i].x == pb[i].x && pa[i].y == pb[i].y && pa[i].z == pb[i].z) << k;
    for (std::size_t i = 0; i < na.size(); ++i) ASSERT_TRUE(na[i].x == nb[i].x && na[i].y == nb[i].y && na[i].z == nb[i].z) << k;
  }
}

TEST(StreamedFrames, AnObjSequenceStreamsTheFramesItStores) {
  for (const bool normals : {false, true}) {
    const std::vector<std::string> files = write_obj_frames(temp_dir(normals ? "stream_obj_n" : "stream_obj"), 5, normals);
    const Scene stored = load_obj_sequence(files, ObjReader::fast, FrameLoading::stored);
    const Scene streamed = load_obj_sequence(files, ObjReader::fast, FrameLoading::streamed);
    EXPECT_EQ(dynamic_cast<const StreamedFrames*>(stored.frames.get()), nullptr);
    const auto* s = dynamic_cast<const StreamedFrames*>(streamed.frames.get());
    ASSERT_NE(s, nullptr);
    expect_same_frames(stored, streamed);
    EXPECT_EQ(s->misses(), 0u);
    // Through a FrameData, as the renderer reads them.
    for (std::size_t k = 0; k < 5; ++k) {
      const FrameData a(stored, k), b(streamed, k);
      EXPECT_EQ(a.view().bounds(), b.view().bounds()) << k;
    }
  }
}

TEST(StreamedFrames, AStreamedFrameWithAnotherTopologyIsAnErrorNamingItsFile) {
  const std::vector<std::string> files = write_obj_frames(temp_dir("stream_obj_topo"), 4, false, 2);
  const Scene stored = load_obj_sequence(files, ObjReader::fast, FrameLoading::stored);
  EXPECT_EQ(stored.topologies.size(), 4u) << "stored, a frame may change its topology";
  const Scene streamed = load_obj_sequence(files, ObjReader::fast, FrameLoading::streamed);
  std::vector<Vec3> p;
  streamed.frames->positions(0, p);
  streamed.frames->positions(1, p);
  try {
    streamed.frames->positions(2, p);
    FAIL() << "frame 2 has another topology";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find(files[2]), std::string::npos) << m;
    EXPECT_NE(m.find("not the first frame's"), std::string::npos) << m;
  }
}

TEST(StreamedFrames, FramesTooManyForMemoryStreamByThemselves) {
  const std::vector<std::string> files = write_obj_frames(temp_dir("stream_obj_auto"), 40, false);
  const Scene stored = load_obj_sequence(files, ObjReader::fast, FrameLoading::automatic);
  ASSERT_EQ(dynamic_cast<const StreamedFrames*>(stored.frames.get()), nullptr) << "they fit: stored";
  const std::uint64_t all = scene_memory_estimate(stored.vertex_count, stored.triangle_count(), 40);
  const std::uint64_t three = scene_memory_estimate(stored.vertex_count, stored.triangle_count(), 3);
  ASSERT_LT(three, all);
  setenv("ATRACER_MEMORY_LIMIT", std::to_string((all + three) / 2).c_str(), 1);
  Scene streamed;
  try {
    streamed = load_obj_sequence(files, ObjReader::fast, FrameLoading::automatic);
  } catch (...) {
    unsetenv("ATRACER_MEMORY_LIMIT");
    throw;
  }
  unsetenv("ATRACER_MEMORY_LIMIT");
  EXPECT_NE(dynamic_cast<const StreamedFrames*>(streamed.frames.get()), nullptr) << "all 40 do not fit, three do";
  expect_same_frames(stored, streamed);
}

std::string ply_frame(std::size_t k, bool extra = false) {
  std::ostringstream s;
  s << "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
    << "element face " << (extra ? 3 : 2) << "\nproperty list uchar int vertex_indices\nend_header\n";
  const double z = 0.25 * static_cast<double>(k);
  s << "0 0 " << z << "\n1 0 0\n1 1 " << z << "\n0 1 0\n3 0 1 2\n3 0 2 3\n";
  if (extra) s << "3 1 2 3\n";
  return s.str();
}

TEST(StreamedFrames, APlyPatternIsASequenceStoredOrStreamed) {
  const std::string dir = temp_dir("stream_ply");
  for (std::size_t k = 0; k < 3; ++k) write_text(dir + "/frame_" + std::to_string(k) + ".ply", ply_frame(k));
  const std::string pattern = dir + "/frame_%d.ply";
  const Scene stored = load_scene_path(pattern);
  EXPECT_EQ(stored.frame_count(), 3u);
  LoadOptions stream;
  stream.stream_frames = true;
  const Scene streamed = load_scene_path(pattern, stream);
  ASSERT_NE(dynamic_cast<const StreamedFrames*>(streamed.frames.get()), nullptr);
  expect_same_frames(stored, streamed);
  std::vector<Vec3> p;
  stored.frames->positions(2, p);
  EXPECT_EQ(p[0].z, 0.5f);
  const Scene glob = load_scene_path(dir + "/frame_*.ply");
  expect_same_frames(stored, glob);
  // One PLY is still one frame, and a frame with other faces names its file.
  EXPECT_EQ(load_scene_path(dir + "/frame_1.ply").frame_count(), 1u);
  write_text(dir + "/frame_3.ply", ply_frame(3, true));
  try {
    (void)load_scene_path(pattern);
    FAIL() << "frame 3 has another face";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(dir + "/frame_3.ply"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("keeps the first frame's faces"), std::string::npos) << e.what();
  }
}

TEST(StreamedFrames, TheCommandLineRendersTheSameImagesStreamed) {
  const std::string dir = temp_dir("stream_cli");
  write_obj_frames(dir, 4, true);
  std::string out[2];
  for (int s = 0; s < 2; ++s) {
    const std::string o = dir + (s ? "/streamed" : "/stored");
    std::string log;
    const int code = run_command(std::string(ATRACER_BINARY) + " --scene " + dir + "/f_%d.obj -res 24 16 -q -save --out " + o +
                                     (s ? " --stream-frames" : ""),
                                 &log);
    ASSERT_EQ(code, 0) << log;
    for (int k = 0; k < 4; ++k) {
      char name[32];
      std::snprintf(name, sizeof name, "/frame_%05d.png", k);
      out[s] += read_text(o + name);
    }
  }
  EXPECT_FALSE(out[0].empty());
  EXPECT_TRUE(out[0] == out[1]) << "the same images from stored and streamed frames";
}

}  // namespace
}  // namespace atracer::test
