// The image decoders behind sensor_msgs/CompressedImage: a header that claims a huge picture is
// refused before anything is decoded or allocated, and bytes that are neither PNG nor JPEG never
// reach OpenCV's other decoders. (Decoding itself is tested through the bag and MCAP readers.)
#include "crossgait/data/recording.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <stdexcept>
#include <string>
#include <vector>

namespace crossgait::data {
namespace {

std::string error_of(const std::string& format, const std::vector<uint8_t>& bytes) {
  try {
    compressed_image_to_rgb(format, bytes.data(), bytes.size());
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "(no error)";
}

void put_be(std::vector<uint8_t>& b, size_t at, uint32_t v, int n) {
  for (int i = n - 1; i >= 0; --i, v >>= 8) b[at + static_cast<size_t>(i)] = static_cast<uint8_t>(v & 0xFF);
}

TEST(CompressedImage, AHeaderClaimingAHugePictureIsRefused) {
  const cv::Mat picture(6, 10, CV_8UC3, cv::Scalar(10, 200, 30));
  std::vector<uint8_t> png, jpeg;
  ASSERT_TRUE(cv::imencode(".png", picture, png));
  ASSERT_TRUE(cv::imencode(".jpg", picture, jpeg));
  EXPECT_EQ(compressed_image_to_rgb("png", png.data(), png.size()).size(), cv::Size(10, 6));
  EXPECT_EQ(compressed_image_to_rgb("jpeg", jpeg.data(), jpeg.size()).size(), cv::Size(10, 6));

  // PNG: width and height are the IHDR chunk's first 8 bytes (offset 16, big-endian).
  auto huge_png = png;
  put_be(huge_png, 16, 65535, 4);
  put_be(huge_png, 20, 65535, 4);
  EXPECT_NE(error_of("png", huge_png).find("claims 65535 x 65535 pixels"), std::string::npos)
      << error_of("png", huge_png);
  // JPEG: the start-of-frame segment (0xFFC0) holds height then width after the precision byte.
  auto huge_jpeg = jpeg;
  size_t sof = 2;
  while (sof + 1 < huge_jpeg.size() && !(huge_jpeg[sof] == 0xFF && huge_jpeg[sof + 1] == 0xC0)) ++sof;
  ASSERT_LT(sof + 9, huge_jpeg.size());
  put_be(huge_jpeg, sof + 5, 60000, 2);
  put_be(huge_jpeg, sof + 7, 50000, 2);
  EXPECT_NE(error_of("jpeg", huge_jpeg).find("claims 50000 x 60000 pixels"), std::string::npos)
      << error_of("jpeg", huge_jpeg);

  // Other formats OpenCV could decode (here a BMP) are not camera data of the declared type.
  std::vector<uint8_t> bmp;
  ASSERT_TRUE(cv::imencode(".bmp", picture, bmp));
  EXPECT_NE(error_of("png", bmp).find("neither PNG nor JPEG"), std::string::npos) << error_of("png", bmp);
  EXPECT_NE(error_of("jpeg", {0xFF, 0xD8, 0xFF, 0xD9}).find("without a frame header"), std::string::npos);
}

}  // namespace
}  // namespace crossgait::data
