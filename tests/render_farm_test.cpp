// The pieces of `atracer render` that one process and MPI ranks share
// (app/render_farm.h): chunks of whole -fpb periods, --resume, stats rows in
// frame order, and --distribute tiles assembled in one process. The MPI runs
// themselves are in mpi_test.cpp.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <set>
#include <sstream>
#include <thread>

#include "atracer/app/options.h"
#include "atracer/app/render_farm.h"
#include "atracer/app/render_job.h"
#include "atracer/app/stats_writer.h"
#include "atracer/accel/accel.h"
#include "atracer/render/image.h"
#include "atracer/render/integrators.h"
#include "atracer/render/renderer.h"
#include "atracer/scene/texture.h"
#include "test_util.h"

namespace fs = std::filesystem;

namespace atracer::test {
namespace {

std::vector<std::size_t> iota(std::size_t n) {
  std::vector<std::size_t> v(n);
  for (std::size_t i = 0; i < n; ++i) v[i] = i;
  return v;
}

/// Drains a queue: every chunk, in the order handed out.
std::vector<std::vector<std::size_t>> drain(ChunkQueue q) {
  std::vector<std::vector<std::size_t>> out;
  for (auto c = q.next(); !c.empty(); c = q.next()) out.push_back(c);
  return out;
}

TEST(ChunkQueue, HandsOutEveryFrameOnceInOrderWithShrinkingChunks) {
  const auto chunks = drain(ChunkQueue(iota(100), 1, 3, 0));
  std::vector<std::size_t> all;
  for (const auto& c : chunks) {
    for (std::size_t i = 1; i < c.size(); ++i) EXPECT_EQ(c[i], c[i - 1] + 1) << "a chunk is contiguous";
    all.insert(all.end(), c.begin(), c.end());
  }
  EXPECT_EQ(all, iota(100));
  EXPECT_EQ(chunks.front().size(), 16u) << "a sixth of what is left (1/(2 ranks))";
  for (std::size_t i = 1; i < chunks.size(); ++i) EXPECT_LE(chunks[i].size(), chunks[i - 1].size());
  EXPECT_EQ(chunks.back().size(), 1u) << "single frames at the end balance the ranks";
}

TEST(ChunkQueue, ChunksHoldWholeRebuildPeriods) {
  // -fpb 4: a chunk starts where one process would build, so the build/refit pattern is the same.
  for (const auto& c : drain(ChunkQueue(iota(30), 4, 3, 0))) {
    EXPECT_EQ(c.front() % 4, 0u);
    EXPECT_TRUE(c.back() % 4 == 3 || c.back() == 29);
  }
  // --chunk 5 with -fpb 4: rounded up to two periods.
  const auto fixed = drain(ChunkQueue(iota(20), 4, 2, 5));
  ASSERT_EQ(fixed.size(), 3u);
  EXPECT_EQ(fixed[0], (std::vector<std::size_t>{0, 1, 2, 3, 4, 5, 6, 7}));
  EXPECT_EQ(fixed[2], (std::vector<std::size_t>{16, 17, 18, 19}));
  // --resume left gaps: periods are still those of the frame numbers.
  const auto gaps = drain(ChunkQueue({0, 1, 5, 6, 7, 9}, 4, 8, 0));
  EXPECT_EQ(gaps, (std::vector<std::vector<std::size_t>>{{0, 1}, {5, 6, 7}, {9}}));
  // One rank: everything in one chunk (one process renders as it always did).
  EXPECT_EQ(drain(ChunkQueue(iota(7), 2, 1, 0)).size(), 1u);
  EXPECT_TRUE(drain(ChunkQueue({}, 1, 3, 0)).empty());
}

TEST(FarmReport, MissingFramesAsRanges) {
  FarmReport r;
  r.missing = {3, 4, 5, 9, 11, 12};
  EXPECT_EQ(r.missing_text(), "3-5, 9, 11-12");
  EXPECT_FALSE(r.ok());
  EXPECT_TRUE(FarmReport{}.ok());
}

TEST(RenderCoordinator, WritesRowsInFrameOrderAndReportsWhatIsMissing) {
  const std::string dir = temp_dir("farm_order");
  const Options o = parse("-scn marbles --frames 10:14 -res 16 16 -q -statsFile " + dir + "/s.csv");
  const Scene scene = load_scene_for(o);
  ASSERT_EQ(scene.frame_count(), 5u);
  StatsWriter stats(o.stats_file, "bvh", scene.name, 1, 16, 16);
  std::ostringstream log;
  RenderCoordinator c(o, scene, iota(5), 3, &stats, log);
  auto done = [&](unsigned rank, std::size_t frame) {
    FrameStats s;
    s.frame = frame;
    s.render_ms = 1;
    c.frame_done(rank, s);
  };
  done(2, 12);
  EXPECT_FALSE(fs::exists(o.stats_file)) << "row 12 waits for 10 and 11";
  done(0, 10);
  ASSERT_EQ(file_lines(o.stats_file).size(), 2u);
  EXPECT_EQ(file_lines(o.stats_file)[1].substr(0, 3), "10,");
  done(1, 14);
  c.rank_failed(1, "disk full");
  const FarmReport r = c.finish();
  EXPECT_EQ(r.missing, (std::vector<std::size_t>{11, 13}));
  EXPECT_EQ(r.failures, std::vector<std::string>{"rank 1: disk full"});
  EXPECT_EQ(r.rendered, 3u);
  const auto rows = file_lines(o.stats_file);
  const std::vector<std::string> starts = {"frame,", "10,", "12,", "14,"};
  ASSERT_EQ(rows.size(), starts.size()) << "finish writes the rows held back, past the gaps";
  for (std::size_t i = 0; i < rows.size(); ++i) EXPECT_EQ(rows[i].substr(0, starts[i].size()), starts[i]);
  done(0, 11);  // too late: the job is over
  EXPECT_EQ(file_lines(o.stats_file).size(), 4u);
  EXPECT_NE(c.balance_text().find("rank 2: 1 frames"), std::string::npos) << c.balance_text();
}

TEST(RenderCoordinator, ThreadsTakingChunksAndReportingFramesAtOnceGetEachFrameOnce) {
  // Rank 0 calls the coordinator from its render thread and its MPI thread at once (TSan runs this).
  const std::string dir = temp_dir("farm_threads");
  const Options o = parse("-scn marbles -res 16 16 -q -statsFile " + dir + "/s.csv");
  const Scene scene = load_scene_for(o);
  const std::size_t n = scene.frame_count();
  StatsWriter stats(o.stats_file, "bvh", scene.name, 1, 16, 16);
  std::ostringstream log;
  RenderCoordinator c(o, scene, iota(n), 3, &stats, log);
  std::vector<std::vector<std::size_t>> taken(3);
  auto rank = [&](unsigned r) {
    for (auto chunk = c.next_chunk(r); !chunk.empty(); chunk = c.next_chunk(r))
      for (const std::size_t f : chunk) {
        FrameStats s;
        s.frame = f;
        s.render_ms = 1;
        c.frame_done(r, s);
        taken[r].push_back(f);
      }
  };
  std::thread t1(rank, 1), t2(rank, 2);
  rank(0);
  t1.join();
  t2.join();
  std::vector<std::size_t> all;
  for (const auto& t : taken) all.insert(all.end(), t.begin(), t.end());
  std::sort(all.begin(), all.end());
  EXPECT_EQ(all, iota(n)) << "every frame handed out exactly once";
  EXPECT_TRUE(c.finish().ok());
  const auto rows = file_lines(o.stats_file);
  ASSERT_EQ(rows.size(), n + 1);
  for (std::size_t i = 1; i < rows.size(); ++i) EXPECT_EQ(rows[i].substr(0, rows[i].find(',')), std::to_string(i - 1));
}

TEST(RenderJob, TilesInOneProcessGiveTheImagesOfWholeFrames) {
  // Blocks of 64x64 pixels, the edge ones cut: the same pixels, bits and counters as whole frames.
  const std::string dir = temp_dir("farm_tiles");
  const std::string common = " -scn marbles --frames 4:6 -res 150 70 --render ao --ao-samples 2 -fpb 2 -save -q --exr";
  std::ostringstream log;
  const FarmReport whole = run_render_job(parse(common + " --out " + dir + "/whole -statsFile " + dir + "/whole.csv"), log);
  const FarmReport tiles = run_render_job(
      parse(common + " --distribute tiles --out " + dir + "/tiles -statsFile " + dir + "/tiles.csv"), log);
  EXPECT_TRUE(whole.ok());
  EXPECT_TRUE(tiles.ok());
  EXPECT_EQ(tiles.rendered, 3u);
  for (const char* f : {"frame_00004", "frame_00005", "frame_00006"})
    for (const char* ext : {".png", ".exr"}) {
      const std::string a = read_text(dir + "/whole/" + f + ext), b = read_text(dir + "/tiles/" + f + ext);
      EXPECT_FALSE(a.empty());
      EXPECT_EQ(a, b) << f << ext;
    }
  const auto w = file_lines(dir + "/whole.csv"), t = file_lines(dir + "/tiles.csv");
  ASSERT_EQ(w.size(), 4u);
  ASSERT_EQ(t.size(), 4u);
  for (std::size_t i = 1; i < w.size(); ++i) {
    auto fields = [](const std::string& row) {
      std::vector<std::string> f;
      std::istringstream in(row);
      for (std::string x; std::getline(in, x, ',');) f.push_back(x);
      return f;
    };
    const auto a = fields(w[i]), b = fields(t[i]);
    ASSERT_EQ(a.size(), b.size());
    for (std::size_t k : {0, 1, 4, 5, 6, 7, 11}) EXPECT_EQ(a[k], b[k]) << "column " << k << " of row " << i;
  }
  EXPECT_EQ(block_count(parse("-res 150 70").render), 6u);
  const PixelRect edge = block_rect(parse("-res 150 70").render, 5);
  EXPECT_EQ(edge.x0, 128u);
  EXPECT_EQ(edge.x1, 150u);
  EXPECT_EQ(edge.y1, 70u);
}

// The frame loop renders only linear radiance and encodes a PNG's bytes when
// -save writes it: they are the bytes render() gives the same frame in its
// own image, encoded as it goes.
TEST(RenderJob, ASavedPngHoldsTheBytesOfRendersImage) {
  const std::string dir = temp_dir("farm_png");
  const Options o = parse("-scn marbles -res 150 70 --render whitted -save -q --out " + dir);
  const Scene scene = load_scene_for(o);
  FrameRenderer frames(o, scene);
  (void)frames.render_frame(3, true);
  int w = 0, h = 0;
  const std::vector<unsigned char> png = decode_image_rgb8(frame_png_path(dir, 3), w, h, 0);
  const FrameData f(scene, 3);
  auto accel = make_accel(o.structure);
  build_structure(*accel, f.view(), o.build);
  const auto integrator = make_integrator(o.render_mode, o.integrator);
  const RenderResult ref = render(RenderContext(*accel, scene, f.view(), scene.camera_at(3)), *integrator, o.render);
  ASSERT_EQ(w, 150);
  ASSERT_EQ(h, 70);
  ASSERT_EQ(ref.image.rgb.size(), png.size());
  EXPECT_TRUE(png == ref.image.rgb);
  EXPECT_GT(std::count_if(png.begin(), png.end(), [](unsigned char c) { return c > 0 && c < 255; }), 1000)
      << "an image of shades, not one of black and white";
}

TEST(RenderJob, ResumeRendersExactlyTheFramesThatAreNotWhole) {
  const std::string dir = temp_dir("farm_resume");
  const std::string args = "-scn marbles --frames 0:5 -res 40 30 -save --out " + dir + "/out -statsFile " + dir + "/s.csv";
  std::ostringstream log;
  ASSERT_TRUE(run_render_job(parse(args), log).ok());
  const auto before = file_lines(dir + "/s.csv");
  ASSERT_EQ(before.size(), 7u);
  std::map<std::string, std::string> png;
  for (int f = 0; f <= 5; ++f) png[frame_png_path(dir + "/out", f)] = read_text(frame_png_path(dir + "/out", f));
  fs::remove(frame_png_path(dir + "/out", 2));                                                // gone
  write_text(frame_png_path(dir + "/out", 3), png[frame_png_path(dir + "/out", 3)].substr(0, 60));  // cut short
  {
    Image small(20, 15);
    write_png(frame_png_path(dir + "/out", 4), small);  // whole, but another size
  }
  std::ostringstream resumed;
  const FarmReport r = run_render_job(parse(args + " --resume"), resumed);
  EXPECT_TRUE(r.ok());
  EXPECT_EQ(r.rendered, 3u);
  EXPECT_EQ(r.skipped, 3u);
  std::set<std::string> rendered;
  std::istringstream in(resumed.str());
  for (std::string l; std::getline(in, l);)
    if (l.rfind("frame ", 0) == 0) rendered.insert(l.substr(l.find("(#"), 4));
  EXPECT_EQ(rendered, (std::set<std::string>{"(#2)", "(#3)", "(#4)"})) << resumed.str();
  for (const auto& [path, bytes] : png) EXPECT_EQ(read_text(path), bytes) << path;
  const auto after = file_lines(dir + "/s.csv");
  ASSERT_EQ(after.size(), 7u) << "the skipped frames keep their rows";
  for (std::size_t i : {0, 1, 2, 6}) EXPECT_EQ(after[i], before[i]) << "header and rows of frames 0, 1, 5 kept as they were";
  for (std::size_t i = 1; i < after.size(); ++i) EXPECT_EQ(after[i].substr(0, 2), std::to_string(i - 1) + ",");
  // Nothing left to do: nothing rendered, the stats file as it was.
  const FarmReport again = run_render_job(parse(args + " --resume"), resumed);
  EXPECT_EQ(again.rendered, 0u);
  EXPECT_EQ(file_lines(dir + "/s.csv"), after);
}

TEST(RenderJob, ResumeRendersAgainAWholeFrameWithoutAStatsRow) {
  // A rank killed after writing its frame but before rank 0 heard of it: the
  // frame is whole, its row is missing; --resume must not lose the row.
  const std::string dir = temp_dir("farm_resume_row");
  const std::string args = "-scn marbles --frames 0:5 -res 24 24 -save --out " + dir + "/out -statsFile " + dir + "/s.csv";
  std::ostringstream log;
  ASSERT_TRUE(run_render_job(parse(args), log).ok());
  auto rows = file_lines(dir + "/s.csv");
  const auto full = rows;
  rows.erase(rows.begin() + 4);  // frame 3's row
  std::string text;
  for (const auto& r : rows) text += r + "\n";
  write_text(dir + "/s.csv", text);
  const FarmReport r = run_render_job(parse(args + " --resume"), log);
  EXPECT_EQ(r.rendered, 1u);
  EXPECT_EQ(csv_column(file_lines(dir + "/s.csv"), 0), csv_column(full, 0));
}

TEST(RenderJob, ResumeKeepsTheScheduleOfRebuildsAndEveryOtherRow) {
  const std::string dir = temp_dir("farm_resume_fpb");
  const std::string out = " -save --out " + dir + "/out -statsFile " + dir + "/s.csv";
  std::ostringstream log;
  ASSERT_TRUE(run_render_job(parse("-scn marbles --frames 0:9 -res 24 24 -fpb 4" + out), log).ok());
  const auto full = file_lines(dir + "/s.csv");
  fs::remove(frame_png_path(dir + "/out", 2));
  fs::remove(frame_png_path(dir + "/out", 7));
  // Frames 2 and 7 lie inside -fpb periods.
  const FarmReport r = run_render_job(parse("-scn marbles --frames 0:9 -res 24 24 -fpb 4 --resume" + out), log);
  EXPECT_EQ(r.rendered, 2u);
  const auto after = file_lines(dir + "/s.csv");
  EXPECT_EQ(csv_column(after, 0), csv_column(full, 0));
  EXPECT_EQ(csv_column(after, 1), csv_column(full, 1)) << "2 and 7 are refits, as in the full run";
  EXPECT_EQ(csv_column(after, 5), csv_column(full, 5)) << "the same nodes visited: the same refitted tree";
  // A resume of a narrower range keeps the rows outside it, in frame order.
  fs::remove(frame_png_path(dir + "/out", 5));
  EXPECT_EQ(run_render_job(parse("-scn marbles --frames 5:5 -res 24 24 -fpb 4 --resume" + out), log).rendered, 1u);
  EXPECT_EQ(csv_column(file_lines(dir + "/s.csv"), 0), csv_column(full, 0)) << "rows outside --frames are kept";
}

TEST(RenderJob, AResumeThatFailsKeepsTheRowsOfTheFramesAfterIt) {
  const std::string dir = temp_dir("farm_resume_fail");
  const std::string args = "-scn marbles --frames 0:5 -res 24 24 -save -q --out " + dir + "/out -statsFile " + dir + "/s.csv";
  std::ostringstream log;
  ASSERT_TRUE(run_render_job(parse(args), log).ok());
  const auto full = file_lines(dir + "/s.csv");
  fs::remove(frame_png_path(dir + "/out", 1));
  fs::remove(frame_png_path(dir + "/out", 3));
  fs::create_directory(frame_png_path(dir + "/out", 3));  // frame 3 cannot be written
  expect_error([&] { run_render_job(parse(args + " --resume"), log); }, {"frame_00003.png", "folder"});
  EXPECT_EQ(csv_column(file_lines(dir + "/s.csv"), 0), (std::vector<std::string>{"0", "1", "2", "4", "5"}));
}

TEST(RenderJob, ResumeRefusesAStatsFileItCannotKeep) {
  const std::string dir = temp_dir("farm_resume_bad");
  write_text(dir + "/s.csv", "time,fps\n1,2\n");
  std::ostringstream log;
  expect_error([&] { run_render_job(parse("-scn marbles --frames 0:1 -res 8 8 -save -q --resume --out " + dir + "/out -statsFile " + dir + "/s.csv"), log); },
               {dir + "/s.csv:1:", "header"});
  EXPECT_EQ(read_text(dir + "/s.csv"), "time,fps\n1,2\n") << "loses nothing";
  EXPECT_FALSE(fs::exists(frame_png_path(dir + "/out", 0))) << "failed before rendering";
  write_text(dir + "/s.csv", "garbage");
  expect_error([&] { run_render_job(parse("-scn marbles --frames 0:1 -res 8 8 -save -q --resume --out " + dir + "/out -statsFile " + dir + "/s.csv"), log); },
               {dir + "/s.csv:1:", "header"});
  EXPECT_EQ(read_text(dir + "/s.csv"), "garbage");
  ASSERT_TRUE(run_render_job(parse("-scn marbles --frames 0:1 -res 8 8 -save -q --out " + dir + "/out -statsFile " + dir + "/t.csv"), log).ok());
  // A row cut short in a file that is atracer's (its header) is dropped and its frame rendered again (issue 42).
  auto rows = file_lines(dir + "/t.csv");
  write_text(dir + "/t.csv", rows[0] + "\n" + rows[1].substr(0, 12) + "\n" + rows[2] + "\n");
  EXPECT_EQ(run_render_job(parse("-scn marbles --frames 0:1 -res 8 8 -save -q --resume --out " + dir + "/out -statsFile " + dir + "/t.csv"), log).rendered, 1u);
  EXPECT_EQ(csv_column(file_lines(dir + "/t.csv"), 0), (std::vector<std::string>{"0", "1"}));
  // JSON Lines have no header: a file of which no line is a stats row is not atracer's.
  write_text(dir + "/s.jsonl", "{\"frame\":0}\nnot json\n");
  expect_error([&] { run_render_job(parse("-scn marbles --frames 0:1 -res 8 8 -save -q --resume --out " + dir + "/out -statsFile " + dir + "/s.jsonl"), log); },
               {dir + "/s.jsonl:1:", "no line of it is a stats row"});
  EXPECT_EQ(read_text(dir + "/s.jsonl"), "{\"frame\":0}\nnot json\n");
}

/// `text` with the first `from` replaced by `to` (which must be there).
std::string replaced(std::string text, const std::string& from, const std::string& to) {
  const auto at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from << " not in " << text;
  return at == std::string::npos ? text : text.replace(at, from.size(), to);
}

TEST(RenderJob, ResumeDropsMalformedAndForeignRowsAndRendersTheirFramesAgain) {
  // Rows holding a NUL byte, a field short, or another run's -res or --structure
  // used to be kept as this run's (issue 42).
  const std::string dir = temp_dir("farm_resume_drop");
  const std::string args = "-scn marbles --frames 0:5 -res 16 16 -save -q --out " + dir + "/out -statsFile " + dir + "/s.csv";
  std::ostringstream log;
  ASSERT_TRUE(run_render_job(parse(args), log).ok());
  const auto full = file_lines(dir + "/s.csv");
  ASSERT_EQ(full.size(), 7u);
  auto rows = full;
  rows[2].insert(4, std::string(1, '\0'));                           // frame 1: a NUL byte (a crash's zero-filled block)
  rows[3] = rows[3].substr(0, rows[3].rfind(','));                    // frame 2: a field short
  rows[4] = replaced(rows[4], ",marbles,1,16,16,", ",marbles,1,32,32,");  // frame 3: another run's -res
  rows[5] = replaced(rows[5], ",bvh,marbles,", ",sbvh,marbles,");     // frame 4: another run's --structure
  std::string text;
  for (const auto& r : rows) text += r + "\n";
  write_text(dir + "/s.csv", text);
  const FarmReport r = run_render_job(parse(args + " --resume"), log);
  EXPECT_TRUE(r.ok());
  EXPECT_EQ(r.rendered, 4u) << "frames 1-4 rendered again";
  const auto after = file_lines(dir + "/s.csv");
  ASSERT_EQ(after.size(), 7u);
  EXPECT_EQ(csv_column(after, 0), csv_column(full, 0));
  EXPECT_EQ(after[1], full[1]);
  EXPECT_EQ(after[6], full[6]);
  for (const auto& row : after) {
    EXPECT_EQ(row.find('\0'), std::string::npos);
    EXPECT_EQ(static_cast<std::size_t>(std::count(row.begin(), row.end(), ',')), kStatsColumns - 1) << row;
  }
  EXPECT_EQ(csv_column(after, 13), std::vector<std::string>(6, "bvh"));
  EXPECT_EQ(csv_column(after, 16), std::vector<std::string>(6, "16"));
  // JSON Lines alike: a row of another -res.
  const std::string jargs = "-scn marbles --frames 0:1 -res 16 16 -save -q --out " + dir + "/jout -statsFile " + dir + "/s.jsonl";
  ASSERT_TRUE(run_render_job(parse(jargs), log).ok());
  const auto jfull = file_lines(dir + "/s.jsonl");
  write_text(dir + "/s.jsonl", replaced(jfull[0], "\"width\":16", "\"width\":17") + "\n" + jfull[1] + "\n");
  EXPECT_EQ(run_render_job(parse(jargs + " --resume"), log).rendered, 1u);
  EXPECT_NE(file_lines(dir + "/s.jsonl")[0].find("\"width\":16"), std::string::npos);
}

TEST(StatsWriter, ResumeSaysWhichRowsItDrops) {
  const std::string dir = temp_dir("stats_resume_warn");
  const std::string path = dir + "/s.csv";
  FrameStats s;
  const std::string mine = StatsWriter(path, "bvh", "marbles", 1, 16, 16).format(s);
  const std::string other_res = StatsWriter(path, "bvh", "marbles", 1, 32, 16).format(s);
  std::string nul = mine;
  nul[0] = '\0';
  write_text(path, std::string("frame,update,update_ms,render_ms,rays,nodes_visited,tris_tested,node_bytes,ref_bytes,triangle_bytes,"
                               "memory_bytes,nodes,triangles,structure,scene,threads,width,height,sah_cost,rebuild_reason,meshes_built,"
                               "meshes_refitted\n") +
                       mine + nul + other_res + other_res);
  StatsWriter w(path, "bvh", "marbles", 1, 16, 16);
  const auto rows = w.existing_rows();
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(rows.begin()->second, mine);
  ASSERT_EQ(w.resume_warnings().size(), 2u);
  EXPECT_EQ(w.resume_warnings()[0], path + ":3: --resume drops 1 malformed row(s) (the first: it holds a NUL byte); those in this run's frames are rendered again");
  EXPECT_EQ(w.resume_warnings()[1], path + ":4: --resume drops 2 row(s) of another run's settings (the first: -res 32x16, not 16x16); those in this run's frames are rendered again");
}

TEST(RenderJob, ResumeReadsAStatsFileWithCrlfLineEnds) {
  // It was refused as "header is not atracer's" (issue 42); the rows kept end in LF.
  const std::string dir = temp_dir("farm_resume_crlf");
  const std::string args = "-scn marbles --frames 0:2 -res 16 16 -save -q --out " + dir + "/out -statsFile " + dir + "/s.csv";
  std::ostringstream log;
  ASSERT_TRUE(run_render_job(parse(args), log).ok());
  const auto full = file_lines(dir + "/s.csv");
  std::string crlf;
  for (const auto& r : full) crlf += r + "\r\n";
  write_text(dir + "/s.csv", crlf);
  fs::remove(frame_png_path(dir + "/out", 1));
  const FarmReport r = run_render_job(parse(args + " --resume"), log);
  EXPECT_EQ(r.rendered, 1u);
  const auto after = file_lines(dir + "/s.csv");
  ASSERT_EQ(after.size(), 4u);
  for (std::size_t i : {0, 1, 3}) EXPECT_EQ(after[i], full[i]) << "kept, with LF line ends";
  EXPECT_EQ(read_text(dir + "/s.csv").find('\r'), std::string::npos);
}

TEST(RenderOptions, ClusterFlags) {
  EXPECT_TRUE(parse("--resume -save").resume);
  EXPECT_TRUE(parse("--distribute tiles").distribute_tiles);
  EXPECT_FALSE(parse("--distribute frames").distribute_tiles);
  EXPECT_EQ(parse("--chunk 8").chunk, 8u);
  expect_error([] { parse("--resume"); }, {"--resume", "-save"});
  expect_error([] { parse("--distribute pixels"); }, {"--distribute", "frames or tiles", "'pixels'"});
  expect_error([] { parse("--chunk 0"); }, {"--chunk"});
  expect_error([] { parse("--chunk 4 --distribute tiles"); }, {"--chunk", "tiles"});
  expect_error([] { parse("--resume -save --headless-loop"); }, {"--resume", "loop"});
  expect_error([] { parse("info --distribute tiles"); }, {"--distribute", "render"});
}

}  // namespace
}  // namespace atracer::test
