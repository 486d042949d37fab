// NumPy .npy files (format 1.0), so users inspect outputs with numpy.load.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace crossgait::util {

struct NpyArray {
  std::string descr;           // numpy dtype string, e.g. "<f4"
  std::vector<int64_t> shape;  // C order
  std::vector<char> data;      // raw little-endian bytes
};

// Writes atomically (temporary file, then rename). descr: "<f4", "<f8", "<i8", "|u1".
void write_npy(const std::filesystem::path& file, const NpyArray& array);

// Reads a C-order .npy of the dtypes above; std::runtime_error naming the file otherwise.
NpyArray read_npy(const std::filesystem::path& file);

}  // namespace crossgait::util
