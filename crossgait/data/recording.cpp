#include "crossgait/data/recording.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cctype>
#include <climits>
#include <fstream>
#include <map>
#include <string>
#include <string_view>
#include <utility>
#include <system_error>

#include "crossgait/data/mcap_reader.h"
#include "crossgait/data/ros1_bag_reader.h"

namespace crossgait::data {

std::unique_ptr<RecordingReader> open_recording(const std::filesystem::path& file) {
  std::error_code ec;
  if (std::filesystem::is_directory(file, ec)) {
    // rosbag2 records into a directory: the MCAP or SQLite file is inside.
    throw RecordingError(file.string() +
                         ": is a directory; for a ROS 2 bag, open the .mcap file inside it");
  }
  std::ifstream in(file, std::ios::binary);
  if (!in) throw RecordingError(file.string() + ": cannot open for reading");
  // By content, not extension: both formats are often renamed or left as *.active.
  std::string head(16, '\0');
  in.read(head.data(), static_cast<std::streamsize>(head.size()));
  head.resize(static_cast<size_t>(in.gcount()));
  const auto starts_with = [&](std::string_view magic) { return head.rfind(magic, 0) == 0; };

  // Every "#ROSBAG V" goes to the bag reader, which names the version it does not support.
  if (starts_with("#ROSBAG V")) return std::make_unique<Ros1BagReader>(file);
  if (starts_with(std::string_view("\x89MCAP0\r\n", 8))) {
    return std::make_unique<McapRecordingReader>(file);
  }
  std::string hint;
  if (starts_with(std::string_view("SQLite format 3\0", 16))) {
    hint = " This is a ROS 2 SQLite (.db3) bag: convert it to MCAP with `ros2 bag convert`.";
  } else if (head.empty()) {
    hint = " The file is empty.";
  }
  throw RecordingError(file.string() +
                       ": not a supported recording; supported are ROS 1 bags (format V2.0, "
                       "starting \"#ROSBAG V2.0\") and MCAP files (ROS 2 bags, starting "
                       "\"\\x89MCAP0\\r\\n\")." +
                       hint);
}

}  // namespace crossgait::data

namespace crossgait::data {

cv::Mat raw_image_to_rgb(const std::string& encoding, uint32_t width, uint32_t height,
                         uint32_t step, const uint8_t* data, size_t size) {
  // Channels in the message, and the OpenCV conversion to RGB (-1: none, already RGB).
  static const std::map<std::string, std::pair<int, int>, std::less<>> kEncodings = {
      {"rgb8", {3, -1}},
      {"bgr8", {3, cv::COLOR_BGR2RGB}},
      {"rgba8", {4, cv::COLOR_RGBA2RGB}},
      {"bgra8", {4, cv::COLOR_BGRA2RGB}},
      {"mono8", {1, cv::COLOR_GRAY2RGB}}};
  const auto known = kEncodings.find(encoding);
  if (known == kEncodings.end()) {
    throw std::invalid_argument("unsupported image encoding '" + encoding +
                                "' (supported: rgb8, bgr8, rgba8, bgra8, mono8; or "
                                "sensor_msgs/CompressedImage with jpeg or png)");
  }
  const auto [channels, conversion] = known->second;
  const uint64_t row = uint64_t{width} * static_cast<uint64_t>(channels);
  if (width == 0 || height == 0 || width > INT_MAX / 4 || height > INT_MAX / 4 || step < row ||
      size < uint64_t{step} * (height - 1) + row) {
    throw std::invalid_argument("inconsistent " + encoding + " image (" + std::to_string(width) +
                                "x" + std::to_string(height) + ", step " + std::to_string(step) +
                                ", " + std::to_string(size) + " bytes of data)");
  }
  // A header over the message's bytes (`step` carries any row padding), copied out.
  const cv::Mat view(static_cast<int>(height), static_cast<int>(width), CV_8UC(channels),
                     const_cast<uint8_t*>(data), step);
  cv::Mat rgb;
  if (conversion < 0) {
    rgb = view.clone();
  } else {
    cv::cvtColor(view, rgb, conversion);
  }
  return rgb;
}

namespace {

// Camera pictures are at most this wide or tall; a header claiming more is damage, refused
// before the decoder allocates for it.
constexpr uint32_t kMaxImageSide = 8192;

uint32_t big_endian(const uint8_t* p, int bytes) {
  uint32_t v = 0;
  for (int i = 0; i < bytes; ++i) v = (v << 8) | p[i];
  return v;
}

// The width and height a PNG or JPEG header claims; invalid_argument for anything else, so that
// none of OpenCV's other decoders ever sees the bytes.
std::pair<uint32_t, uint32_t> claimed_size(const uint8_t* data, size_t size) {
  static const uint8_t kPng[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (size >= 24 && std::equal(kPng, kPng + 8, data)) {
    return {big_endian(data + 16, 4), big_endian(data + 20, 4)};  // IHDR, the first chunk
  }
  if (size >= 4 && data[0] == 0xFF && data[1] == 0xD8) {
    // JPEG: markers until a start-of-frame (SOF0-SOF15 but DHT, JPG and DAC) gives the size.
    for (size_t i = 2; i + 3 < size;) {
      if (data[i] != 0xFF) break;
      const uint8_t marker = data[i + 1];
      if (marker == 0xFF) { ++i; continue; }  // fill byte
      if (marker == 0x01 || (marker >= 0xD0 && marker <= 0xD7)) { i += 2; continue; }
      const size_t length = big_endian(data + i + 2, 2);
      const bool sof = marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 && marker != 0xC8 && marker != 0xCC;
      if (sof && length >= 7 && i + 9 <= size) return {big_endian(data + i + 7, 2), big_endian(data + i + 5, 2)};
      if (length < 2) break;
      i += 2 + length;
    }
    throw std::invalid_argument("JPEG data without a frame header (" + std::to_string(size) + " bytes)");
  }
  throw std::invalid_argument("the image data is neither PNG nor JPEG (" + std::to_string(size) + " bytes)");
}

}  // namespace

cv::Mat compressed_image_to_rgb(const std::string& format, const uint8_t* data, size_t size) {
  std::string lower = format;
  std::transform(lower.begin(), lower.end(), lower.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  const auto has = [&](std::string_view word) { return lower.find(word) != std::string::npos; };
  if (has("compresseddepth") || !(lower.empty() || has("jpeg") || has("jpg") || has("png"))) {
    throw std::invalid_argument("unsupported CompressedImage format '" + format +
                                "' (supported: jpeg, png colour or mono images)");
  }
  const auto [width, height] = claimed_size(data, size);
  if (width == 0 || height == 0 || width > kMaxImageSide || height > kMaxImageSide) {
    throw std::invalid_argument("the '" + format + "' image claims " + std::to_string(width) + " x " +
                                std::to_string(height) + " pixels (at most " + std::to_string(kMaxImageSide) +
                                " a side): damaged data");
  }
  cv::Mat bgr;
  if (size <= INT_MAX) {
    try {
      const cv::Mat bytes(1, static_cast<int>(size), CV_8UC1, const_cast<uint8_t*>(data));
      bgr = cv::imdecode(bytes, cv::IMREAD_COLOR);
    } catch (const cv::Exception&) {
      bgr.release();
    }
  }
  if (bgr.empty()) {
    throw std::invalid_argument("cannot decode the '" + format + "' image data (" +
                                std::to_string(size) + " bytes)");
  }
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);  // imdecode gives BGR
  return rgb;
}

}  // namespace crossgait::data
