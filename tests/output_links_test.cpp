// Outputs and symbolic links: no write path of atracer follows a link that
// another user planted in a sticky, world-writable folder (the kernel's
// fs.protected_symlinks rule, which atracer's own link resolving would
// otherwise bypass), while links of one's own, and links elsewhere, are
// followed as documented.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <filesystem>

#include "atracer/util/file_io.h"
#include "test_util.h"

namespace atracer {
namespace {

using test::expect_error;
using test::read_text;
using test::run_command;
using test::temp_dir;
using test::write_text;

const std::string kBin = ATRACER_BINARY;
constexpr uid_t kOtherUser = 65534;  // nobody

/// A private sticky world-writable folder (mode 1777, like /tmp) holding a
/// dangling link NAME -> ../precious and a link NAME.existing -> the
/// existing file precious, both owned by another user. Returns the folder;
/// skips the test where links cannot be given to another user (not root).
struct PlantedLinks {
  std::string root, sticky, precious;
  explicit PlantedLinks(const std::string& test, const std::string& name)
      : root(temp_dir(test)), sticky(root + "/sticky"), precious(root + "/precious") {
    std::filesystem::create_directory(sticky);
    ::chmod(sticky.c_str(), 01777);
    std::ofstream(precious) << "precious\n";
    std::filesystem::create_symlink("../precious-new", sticky + "/" + name);
    std::filesystem::create_symlink(precious, sticky + "/" + name + ".existing");
    owned_by_other = ::lchown((sticky + "/" + name).c_str(), kOtherUser, kOtherUser) == 0 &&
                     ::lchown((sticky + "/" + name + ".existing").c_str(), kOtherUser, kOtherUser) == 0;
  }
  bool owned_by_other = false;
};

TEST(OutputLinks, AnotherUsersLinkInAStickyFolderIsNotFollowed) {
  PlantedLinks p("links_atomic", "out.ats");
  if (!p.owned_by_other) GTEST_SKIP() << "cannot give a link to another user (not root)";
  expect_error([&] { write_file_atomic(p.sticky + "/out.ats", "forged"); },
               {p.sticky + "/out.ats", "refusing to follow the symbolic link", "sticky world-writable folder"});
  expect_error([&] { write_file_atomic(p.sticky + "/out.ats.existing", "forged"); }, {"refusing to follow"});
  expect_error([&] { (void)open_output_fd(p.sticky + "/out.ats.existing", O_APPEND); }, {"refusing to follow"});
  EXPECT_EQ(read_text(p.precious), "precious\n");
  EXPECT_FALSE(std::filesystem::exists(p.root + "/precious-new"));
  EXPECT_TRUE(std::filesystem::is_symlink(p.sticky + "/out.ats"));  // nothing removed either
}

TEST(OutputLinks, OwnLinksAndLinksOutsideStickyFoldersAreFollowed) {
  PlantedLinks p("links_own", "out.txt");
  // Links of one's own in the sticky folder: followed, the link stays.
  const std::string own = p.sticky + "/mine";
  std::filesystem::create_symlink(p.precious, own);
  write_file_atomic(own, "new\n");
  EXPECT_EQ(read_text(p.precious), "new\n");
  EXPECT_TRUE(std::filesystem::is_symlink(own));
  // Another user's link in a folder that is not sticky: the folder's owner chose it.
  const std::string plain = p.root + "/plain-link";
  std::filesystem::create_symlink(p.precious, plain);
  (void)::lchown(plain.c_str(), kOtherUser, kOtherUser);
  write_file_atomic(plain, "again\n");
  EXPECT_EQ(read_text(p.precious), "again\n");
}

TEST(OutputLinks, BuildAndRenderRefuseAPlantedLink) {
  PlantedLinks p("links_cli", "dragon.ats");
  if (!p.owned_by_other) GTEST_SKIP() << "cannot give a link to another user (not root)";
  std::string out;
  EXPECT_EQ(run_command(kBin + " build -scn bunny --structure bvh -o " + p.sticky + "/dragon.ats", &out), 1) << out;
  EXPECT_NE(out.find("refusing to follow the symbolic link"), std::string::npos) << out;
  std::filesystem::create_symlink(p.precious, p.sticky + "/stats.csv");
  ASSERT_EQ(::lchown((p.sticky + "/stats.csv").c_str(), kOtherUser, kOtherUser), 0);
  EXPECT_EQ(run_command(kBin + " -scn bunny -res 8 8 -q -statsFile " + p.sticky + "/stats.csv", &out), 1) << out;
  EXPECT_NE(out.find("refusing to follow"), std::string::npos) << out;
  // A planted link to a folder: --out /tmp/out -> ~ would put the frames there.
  std::filesystem::create_directory(p.root + "/home");
  std::filesystem::create_symlink(p.root + "/home", p.sticky + "/out");
  ASSERT_EQ(::lchown((p.sticky + "/out").c_str(), kOtherUser, kOtherUser), 0);
  EXPECT_EQ(run_command(kBin + " -scn bunny -res 8 8 -q --frames 0:0 -save --out " + p.sticky + "/out", &out), 1) << out;
  EXPECT_NE(out.find("refusing to follow the symbolic link " + p.sticky + "/out"), std::string::npos) << out;
  EXPECT_TRUE(std::filesystem::is_empty(p.root + "/home"));
  EXPECT_EQ(read_text(p.precious), "precious\n");
  EXPECT_FALSE(std::filesystem::exists(p.root + "/precious-new"));
}

TEST(OutputLinks, AnotherUsersFifoInAStickyFolderIsNotWritten) {
  PlantedLinks p("links_fifo", "unused");
  if (!p.owned_by_other) GTEST_SKIP() << "cannot give a file to another user (not root)";
  const std::string fifo = p.sticky + "/hits";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0666), 0);
  ASSERT_EQ(::lchown(fifo.c_str(), kOtherUser, kOtherUser), 0);
  write_text(p.root + "/r.txt", "0 0 -1 0 0 1\n");
  std::string out;
  // The FIFO has a reader, so only the ownership rule can stop the write.
  EXPECT_EQ(run_command("(timeout 20 cat " + fifo + " > " + p.root + "/read.txt 2>/dev/null &) ; " + kBin +
                            " query -scn bunny --rays " + p.root + "/r.txt --hits " + fifo,
                        &out),
            1)
      << out;
  EXPECT_NE(out.find("refusing to write to a FIFO of user 65534"), std::string::npos) << out;
}

TEST(OutputLinks, AFifoSwappedForALinkWhileWaitingForAReaderIsRefused) {
  // The tester's race: the output is a FIFO when atracer looks, and another
  // user's link to a file of ours when it opens (it polls for a reader); the
  // link was followed. Whether the swap lands before atracer looks (the link
  // rule) or while it waits (O_NOFOLLOW), nothing is written. The swap is one
  // rename, so atracer never finds the path missing in between.
  PlantedLinks p("links_fifo_swap", "unused");
  if (!p.owned_by_other) GTEST_SKIP() << "cannot give a link to another user (not root)";
  const std::string fifo = p.sticky + "/hits";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0644), 0);
  write_text(p.root + "/r.txt", "0 0 -1 0 0 1\n");
  std::string out;
  const int rc = run_command("(" + kBin + " query -scn bunny --rays " + p.root + "/r.txt --hits " + fifo +
                                 " 2>&1; echo rc=$?) & sleep 1.5; ln -s " + p.precious + " " + p.sticky +
                                 "/.swap; chown -h 65534:65534 " + p.sticky + "/.swap; mv -Tf " + p.sticky + "/.swap " +
                                 fifo + "; wait",
                             &out);
  EXPECT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("rc=1"), std::string::npos) << out;
  EXPECT_TRUE(out.find("it became a symbolic link while atracer ran") != std::string::npos ||
              out.find("refusing to follow the symbolic link") != std::string::npos)
      << out;
  EXPECT_EQ(read_text(p.precious), "precious\n");
}

}  // namespace
}  // namespace atracer
