// Camera frames as files and crops, without LibTorch (the importer and the runtime use these).
#pragma once

#include <opencv2/core.hpp>

#include <filesystem>
#include <stdexcept>
#include <string>

namespace crossgait::data {

class ImageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Reads an image file as 8-bit RGB (grey images are expanded); ImageError naming the file if it
// cannot be decoded.
cv::Mat load_rgb_image(const std::filesystem::path& file);

// The bottom-centre crop x crop square (a view); ImageError if the image is smaller.
cv::Mat bottom_centre_crop(const cv::Mat& rgb, int crop, const std::string& source);

}  // namespace crossgait::data
