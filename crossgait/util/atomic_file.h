// Replacing a file so that a crash leaves either the old file or the new one, never half of
// one: the contents go to a temporary beside it (same folder, so the rename cannot cross file
// systems), are synced, the temporary is renamed over the file and the folder is synced.
#pragma once

#include <filesystem>
#include <initializer_list>
#include <stdexcept>
#include <string_view>

namespace crossgait::util {

class FileWriteError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Writes `contents` to `file` atomically (creates no folders). FileWriteError naming the file and
// the system's reason on failure; the temporary is removed then.
void write_file_atomically(const std::filesystem::path& file, std::string_view contents);
// The same for contents in parts, written one after another (no copy into one buffer).
void write_file_atomically(const std::filesystem::path& file,
                           std::initializer_list<std::string_view> parts);

// For writers that produce the temporary themselves (HDF5, rosbag, OpenCV, LibTorch): syncs
// `temporary` to disk, renames it over `file` and syncs the folder, so that after a crash `file`
// is the old contents or the new, never empty. FileWriteError naming `file` on failure (the
// temporary is removed then).
void commit_file(const std::filesystem::path& temporary, const std::filesystem::path& file);

// Syncs the folder holding `path`, so that a rename into it survives a power cut. Best effort:
// some file systems refuse to sync a folder.
void sync_folder_of(const std::filesystem::path& path);

}  // namespace crossgait::util
