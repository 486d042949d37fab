// Plain CDR (XCDR1), the encoding of ROS 2 messages on the wire and in rosbag2 files: a 4-byte
// encapsulation header, then each primitive aligned to its own size, counted from the end of
// that header. Reading only; every read is bounds-checked.
#pragma once

#include <bit>
#include <cstdint>
#include <sstream>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

namespace crossgait::data {

// Malformed CDR or message content; the message says which field and where. Callers add the
// file, the offset or the topic.
class CdrError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class CdrReader {
 public:
  using Bytes = std::span<const uint8_t>;

  explicit CdrReader(Bytes message) {
    if (message.size() < 4) {
      throw CdrError(cat("the message has ", message.size(),
                         " bytes, too few for the CDR encapsulation header"));
    }
    if (message[0] != 0 || message[1] > 1) {
      throw CdrError(cat("CDR encapsulation ", static_cast<int>(message[0]), ",",
                         static_cast<int>(message[1]),
                         " is not supported (only plain CDR, 0,1 little- or 0,0 big-endian)"));
    }
    big_endian_ = message[1] == 0;
    body_ = message.subspan(4);
  }

  size_t remaining() const { return body_.size() - pos_; }

  Bytes take(uint64_t n, std::string_view field) {
    if (n > remaining()) {
      throw CdrError(cat("field '", field, "' needs ", n, " bytes at CDR byte ", pos_,
                         " but the message has ", remaining(), " left"));
    }
    const Bytes out = body_.subspan(pos_, n);
    pos_ += n;
    return out;
  }

  template <class T>
  T read(std::string_view field) {
    static_assert(std::is_arithmetic_v<T>);
    align(sizeof(T), field);
    const Bytes b = take(sizeof(T), field);
    uint64_t bits = 0;
    for (size_t i = 0; i < sizeof(T); ++i) {
      const size_t byte = big_endian_ ? i : sizeof(T) - 1 - i;
      bits = bits << 8 | b[byte];
    }
    using Unsigned = std::conditional_t<
        sizeof(T) == 1, uint8_t,
        std::conditional_t<sizeof(T) == 2, uint16_t,
                           std::conditional_t<sizeof(T) == 4, uint32_t, uint64_t>>>;
    return std::bit_cast<T>(static_cast<Unsigned>(bits));
  }

  std::string string(std::string_view field) {
    Bytes b = take(read<uint32_t>(field), field);
    if (!b.empty() && b.back() == 0) b = b.first(b.size() - 1);  // the length counts the NUL
    return {b.begin(), b.end()};
  }

  // A sequence's element count, checked against the bytes left so that a corrupt count cannot
  // make us allocate or loop past the message.
  uint32_t count(std::string_view field, size_t min_element_size) {
    const uint32_t n = read<uint32_t>(field);
    if (uint64_t{n} * min_element_size > remaining()) {
      throw CdrError(cat("sequence '", field, "' claims ", n, " elements but the message has ",
                         remaining(), " bytes left"));
    }
    return n;
  }

  // n float64 values; an empty array is not aligned (as Fast-CDR writes it).
  void doubles(double* out, size_t n, std::string_view field) {
    for (size_t i = 0; i < n; ++i) out[i] = read<double>(field);
  }
  std::vector<double> double_sequence(std::string_view field) {
    std::vector<double> values(count(field, sizeof(double)));
    doubles(values.data(), values.size(), field);
    return values;
  }
  Bytes octet_sequence(std::string_view field) { return take(count(field, 1), field); }

 private:
  template <class... Args>
  static std::string cat(const Args&... args) {
    std::ostringstream out;
    (out << ... << args);
    return out.str();
  }
  void align(size_t size, std::string_view field) { take((size - pos_ % size) % size, field); }

  Bytes body_;
  size_t pos_ = 0;
  bool big_endian_ = false;
};

}  // namespace crossgait::data
