// Plain CDR (XCDR1) little-endian writing, the counterpart of cdr.h's reader: a 4-byte
// encapsulation header (0, 1, 0, 0), then each primitive aligned to its own size counted from
// the end of that header, strings with their length (NUL included) and a NUL, sequences with a
// uint32 count.
#pragma once

#include <cstdint>
#include <cstring>
#include <string>
#include <type_traits>
#include <vector>

namespace crossgait::data {

class CdrWriter {
 public:
  CdrWriter() : bytes_{0x00, 0x01, 0x00, 0x00} {}

  template <class T>
  void put(T value) {
    static_assert(std::is_arithmetic_v<T>);
    align(sizeof(T));
    const auto* p = reinterpret_cast<const uint8_t*>(&value);  // x86-64 and ARM: little-endian
    bytes_.insert(bytes_.end(), p, p + sizeof(T));
  }
  void put_string(const std::string& s) {
    put(static_cast<uint32_t>(s.size() + 1));
    bytes_.insert(bytes_.end(), s.begin(), s.end());
    bytes_.push_back(0);
  }
  void put_bytes(const uint8_t* data, size_t n) {  // sequence<uint8>
    put(static_cast<uint32_t>(n));
    bytes_.insert(bytes_.end(), data, data + n);
  }
  template <class T>
  void put_sequence(const std::vector<T>& values) {
    put(static_cast<uint32_t>(values.size()));
    for (const T& v : values) put(v);
  }
  void put_strings(const std::vector<std::string>& values) {
    put(static_cast<uint32_t>(values.size()));
    for (const auto& v : values) put_string(v);
  }
  const std::vector<uint8_t>& bytes() const { return bytes_; }

 private:
  void align(size_t n) {
    while ((bytes_.size() - 4) % n) bytes_.push_back(0);
  }
  std::vector<uint8_t> bytes_;
};

}  // namespace crossgait::data
