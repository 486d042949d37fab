// write_file_atomically: the file holds exactly the new contents, an old file is replaced whole,
// no temporary is left behind, and a failure names the file and leaves what was there.
#include "crossgait/util/atomic_file.h"

#include <gtest/gtest.h>

#include "crossgait/testing/full_disk.h"

#include <fstream>
#include <sstream>
#include <string>

namespace crossgait::util {
namespace {

namespace fs = std::filesystem;

std::string read(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

fs::path fresh_dir(const std::string& name) {
  const auto dir = fs::temp_directory_path() /
                   ("crossgait_atomic_" + name + "_" +
                    std::to_string(::testing::UnitTest::GetInstance()->random_seed()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

size_t entries(const fs::path& dir) {
  return static_cast<size_t>(std::distance(fs::directory_iterator(dir), fs::directory_iterator()));
}

TEST(AtomicFile, WritesThePartsInOrderAndReplacesAnOldFileWhole) {
  const auto dir = fresh_dir("write");
  const auto file = dir / "out.bin";
  write_file_atomically(file, std::string(100000, 'x'));
  const std::string binary("a\0b", 3);
  write_file_atomically(file, {"head ", binary, "", " tail"});
  EXPECT_EQ(read(file),
            "head " + binary + " tail");  // shorter than before: nothing of the old file remains
  EXPECT_EQ(entries(dir), 1u);            // no temporary left
  fs::remove_all(dir);
}

TEST(AtomicFile, AFailureNamesTheFileAndLeavesWhatWasThere) {
  const auto dir = fresh_dir("fail");
  try {
    write_file_atomically(dir / "missing_folder" / "out.txt", "text");
    ADD_FAILURE() << "no error";
  } catch (const FileWriteError& e) {
    EXPECT_NE(std::string(e.what()).find("missing_folder/out.txt"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("No such file or directory"), std::string::npos)
        << e.what();
  }
  // A folder in the file's place cannot be replaced by a file: the folder stays, the temporary
  // goes.
  fs::create_directories(dir / "taken" / "inside");
  EXPECT_THROW(write_file_atomically(dir / "taken", "text"), FileWriteError);
  EXPECT_TRUE(fs::is_directory(dir / "taken" / "inside"));
  EXPECT_EQ(entries(dir), 1u);
  fs::remove_all(dir);
}

// A disk that fills up during the write: the error names the file and the reason, the old
// contents stay, no temporary is left, and the same write succeeds once there is room.
TEST(AtomicFile, AFullDiskLeavesTheOldFileAndNamesIt) {
  const auto dir = fresh_dir("full");
  const auto file = dir / "out.bin";
  write_file_atomically(file, "old contents");
  const std::string big(1 << 20, 'n');
  const std::string error = testing::with_full_disk(64 << 10, [&] { write_file_atomically(file, big); });
  EXPECT_NE(error.find(file.string() + ": cannot write"), std::string::npos) << error;
  EXPECT_NE(error.find("File too large"), std::string::npos) << error;
  EXPECT_EQ(read(file), "old contents");
  EXPECT_EQ(entries(dir), 1u);
  // commit_file, for writers that make their own temporary, is all-or-nothing too.
  const auto tmp = dir / "made_by_a_library.tmp";
  std::ofstream(tmp) << "new contents";
  commit_file(tmp, file);
  EXPECT_EQ(read(file), "new contents");
  EXPECT_THROW(commit_file(dir / "absent.tmp", file), FileWriteError);
  EXPECT_EQ(read(file), "new contents");
  write_file_atomically(file, big);
  EXPECT_EQ(read(file).size(), big.size());
  fs::remove_all(dir);
}

}  // namespace
}  // namespace crossgait::util
