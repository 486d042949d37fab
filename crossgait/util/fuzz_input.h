// For libFuzzer targets: the parsers read files by path, so each input becomes an in-memory file
// (memfd) that the parser opens as /proc/self/fd/N. No disk, nothing left behind.
#pragma once

#include <sys/mman.h>
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>

namespace crossgait::util {

class FuzzInputFile {
 public:
  FuzzInputFile(const uint8_t* data, size_t size) {
    fd_ = ::memfd_create("fuzz-input", 0);
    if (fd_ < 0) std::abort();  // the harness cannot run at all: not an input problem
    for (size_t done = 0; done < size;) {
      const ssize_t n = ::write(fd_, data + done, size - done);
      if (n <= 0) std::abort();
      done += static_cast<size_t>(n);
    }
    path_ = "/proc/self/fd/" + std::to_string(fd_);
  }
  ~FuzzInputFile() { ::close(fd_); }
  FuzzInputFile(const FuzzInputFile&) = delete;
  FuzzInputFile& operator=(const FuzzInputFile&) = delete;
  const std::string& path() const { return path_; }

 private:
  int fd_ = -1;
  std::string path_;
};

}  // namespace crossgait::util
