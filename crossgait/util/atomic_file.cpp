#include "crossgait/util/atomic_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <string>

namespace crossgait::util {


void write_file_atomically(const std::filesystem::path& file, std::string_view contents) {
  write_file_atomically(file, {contents});
}

void write_file_atomically(const std::filesystem::path& file,
                           std::initializer_list<std::string_view> parts) {
  // pid and a counter: two processes or two threads writing the same file never share a temporary.
  static std::atomic<unsigned> counter{0};
  auto tmp = file;
  tmp += ".tmp-" + std::to_string(::getpid()) + "-" + std::to_string(counter++);
  auto fail = [&](const std::string& what) {
    const std::string why = std::strerror(errno);
    ::unlink(tmp.c_str());
    throw FileWriteError(file.string() + ": cannot " + what + " (" + why +
                         "; is the folder there and writable, the disk not full?)");
  };
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) fail("create a temporary beside it");
  for (const auto contents : parts) {
    size_t written = 0;
    while (written < contents.size()) {
      const ssize_t n = ::write(fd, contents.data() + written, contents.size() - written);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) {
        ::close(fd);
        fail("write");
      }
      written += static_cast<size_t>(n);
    }
  }
  if (::fsync(fd) != 0) {
    ::close(fd);
    fail("sync");
  }
  if (::close(fd) != 0) fail("close");
  if (::rename(tmp.c_str(), file.c_str()) != 0) fail("replace");
  sync_folder_of(file);
}

void sync_folder_of(const std::filesystem::path& path) {
  const auto folder = path.has_parent_path() ? path.parent_path() : std::filesystem::path(".");
  const int fd = ::open(folder.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return;
  ::fsync(fd);
  ::close(fd);
}

void commit_file(const std::filesystem::path& temporary, const std::filesystem::path& file) {
  auto fail = [&](const std::string& what) {
    const std::string why = std::strerror(errno);
    ::unlink(temporary.c_str());
    throw FileWriteError(file.string() + ": cannot " + what + " (" + why +
                         "; is the folder there and writable, the disk not full?)");
  };
  const int fd = ::open(temporary.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) fail("open its temporary " + temporary.string());
  if (::fsync(fd) != 0) {
    ::close(fd);
    fail("sync its temporary " + temporary.string());
  }
  ::close(fd);
  if (::rename(temporary.c_str(), file.c_str()) != 0) fail("replace it with " + temporary.string());
  sync_folder_of(file);
}

}  // namespace crossgait::util
