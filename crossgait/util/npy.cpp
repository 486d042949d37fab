#include "crossgait/util/npy.h"
#include "crossgait/util/atomic_file.h"

#include <fstream>
#include <map>
#include <numeric>
#include <regex>
#include <stdexcept>

namespace crossgait::util {

namespace {
const std::map<std::string, size_t>& item_sizes() {
  static const std::map<std::string, size_t> sizes = {
      {"<f4", 4}, {"<f8", 8}, {"<i8", 8}, {"<i4", 4}, {"|u1", 1}};
  return sizes;
}

size_t element_count(const std::vector<int64_t>& shape) {
  return std::accumulate(shape.begin(), shape.end(), size_t{1},
                         [](size_t a, int64_t b) { return a * static_cast<size_t>(b); });
}
}  // namespace

void write_npy(const std::filesystem::path& file, const NpyArray& array) {
  auto size = item_sizes().find(array.descr);
  if (size == item_sizes().end()) throw std::runtime_error("write_npy: unsupported dtype " + array.descr);
  if (array.data.size() != element_count(array.shape) * size->second) {
    throw std::runtime_error("write_npy: data size does not match shape for " + file.string());
  }
  std::string shape = "(";
  for (auto d : array.shape) shape += std::to_string(d) + ",";
  if (array.shape.size() > 1) shape.pop_back();
  shape += ")";
  std::string header =
      "{'descr': '" + array.descr + "', 'fortran_order': False, 'shape': " + shape + ", }";
  // Magic (6) + version (2) + length (2) + header + '\n' padded to a multiple of 64.
  const size_t unpadded = 10 + header.size() + 1;
  header.append((64 - unpadded % 64) % 64, ' ');
  header += '\n';
  const uint16_t length = static_cast<uint16_t>(header.size());
  const char preamble[] = {'\x93', 'N', 'U', 'M', 'P', 'Y', 1, 0, static_cast<char>(length & 0xff),
                           static_cast<char>(length >> 8)};
  util::write_file_atomically(file, {std::string_view(preamble, sizeof(preamble)), header,
                                     std::string_view(array.data.data(), array.data.size())});
}

NpyArray read_npy(const std::filesystem::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw std::runtime_error(file.string() + ": cannot open .npy file");
  char magic[8];
  in.read(magic, 8);
  if (!in || std::string(magic, 6) != "\x93NUMPY" || magic[6] != 1) {
    throw std::runtime_error(file.string() + ": not a version-1 .npy file");
  }
  unsigned char length_bytes[2];
  in.read(reinterpret_cast<char*>(length_bytes), 2);
  std::string header(length_bytes[0] | (length_bytes[1] << 8), '\0');
  in.read(header.data(), static_cast<std::streamsize>(header.size()));
  std::smatch m;
  static const std::regex pattern(
      R"('descr':\s*'([^']+)',\s*'fortran_order':\s*(True|False),\s*'shape':\s*\(([^)]*)\))");
  if (!in || !std::regex_search(header, m, pattern)) {
    throw std::runtime_error(file.string() + ": malformed .npy header");
  }
  NpyArray array;
  array.descr = m[1];
  if (m[2] == "True") throw std::runtime_error(file.string() + ": Fortran-order .npy not supported");
  auto size = item_sizes().find(array.descr);
  if (size == item_sizes().end()) {
    throw std::runtime_error(file.string() + ": unsupported .npy dtype " + array.descr);
  }
  std::string dims = m[3];
  static const std::regex number(R"(\d+)");
  for (auto it = std::sregex_iterator(dims.begin(), dims.end(), number); it != std::sregex_iterator();
       ++it) {
    array.shape.push_back(std::stoll(it->str()));
  }
  array.data.resize(element_count(array.shape) * size->second);
  in.read(array.data.data(), static_cast<std::streamsize>(array.data.size()));
  if (!in) throw std::runtime_error(file.string() + ": .npy data is truncated");
  return array;
}

}  // namespace crossgait::util
