// libFuzzer target: the image decoders behind sensor_msgs/Image and CompressedImage. The first
// bytes choose the encoding and the claimed size; the rest is the pixel or file data. Bad input
// must end in std::invalid_argument.
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>

#include "crossgait/data/recording.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace crossgait::data;
  if (size < 7) return 0;
  static const char* const kEncodings[] = {"rgb8", "bgr8", "rgba8", "bgra8", "mono8", "16UC1", "yuv422"};
  static const char* const kFormats[] = {"png", "jpeg", "", "jpg", "16UC1; compressedDepth", "rgb8; png compressed"};
  const uint8_t selector = data[0];
  uint16_t width = 0, height = 0;
  std::memcpy(&width, data + 1, 2);
  std::memcpy(&height, data + 3, 2);
  uint16_t step = 0;
  std::memcpy(&step, data + 5, 2);
  const uint8_t* payload = data + 7;
  const size_t payload_size = size - 7;
  try {
    if (selector & 1) {
      raw_image_to_rgb(kEncodings[(selector >> 1) % 7], width, height, step, payload, payload_size);
    } else {
      compressed_image_to_rgb(kFormats[(selector >> 1) % 6], payload, payload_size);
    }
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
