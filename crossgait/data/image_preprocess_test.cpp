#include "crossgait/data/image_preprocess.h"

#include <gtest/gtest.h>

#include <fstream>
#include <opencv2/imgcodecs.hpp>

#include "crossgait/testing/test_support.h"

namespace crossgait::data {
namespace {

TEST(ImagePreprocess, CropsTheBottomCentreSquare) {
  cv::Mat rgb(300, 400, CV_8UC3);
  for (int y = 0; y < rgb.rows; ++y) {
    for (int x = 0; x < rgb.cols; ++x) rgb.at<cv::Vec3b>(y, x) = cv::Vec3b(x % 256, y % 256, 7);
  }
  auto crop = bottom_centre_crop(rgb, 224, "test");
  ASSERT_EQ(crop.rows, 224);
  // Bottom row of the crop is the image's bottom row; columns are centred: (400-224)/2 = 88.
  EXPECT_EQ(crop.at<cv::Vec3b>(223, 0), cv::Vec3b(88, 299 % 256, 7));
  EXPECT_EQ(crop.at<cv::Vec3b>(0, 0), cv::Vec3b(88, 76, 7));
}

TEST(ImagePreprocess, NormalisesWithImageNetStatisticsInRgbOrder) {
  cv::Mat rgb(16, 16, CV_8UC3, cv::Scalar(255, 0, 128));
  auto t = to_encoder_input(rgb, 16);
  ASSERT_EQ(t.sizes(), torch::IntArrayRef({3, 16, 16}));
  EXPECT_NEAR(t[0][3][3].item<float>(), (1.0 - 0.485) / 0.229, 1e-5);
  EXPECT_NEAR(t[1][3][3].item<float>(), (0.0 - 0.456) / 0.224, 1e-5);
  EXPECT_NEAR(t[2][3][3].item<float>(), (128 / 255.0 - 0.406) / 0.225, 1e-5);
}

TEST(ImagePreprocess, ResizesALargerCropToTheEncoderSize) {
  VisionConfig v;
  v.image_size = 112;
  v.crop = 224;
  cv::Mat rgb(240, 320, CV_8UC3, cv::Scalar(10, 20, 30));
  EXPECT_EQ(preprocess_camera_frame(rgb, v, "test").sizes(), torch::IntArrayRef({3, 112, 112}));
}

TEST(ImagePreprocess, ClearErrorsForSmallCorruptAndMissingImages) {
  cv::Mat small(100, 100, CV_8UC3);
  try {
    bottom_centre_crop(small, 224, "cam.png");
    FAIL();
  } catch (const ImageError& e) {
    EXPECT_NE(std::string(e.what()).find("cam.png: image is 100x100 px, smaller than the 224 px"),
              std::string::npos);
  }
  auto dir = testing::make_temp_dir("image");
  std::ofstream(dir / "bad.png") << "not a png";
  try {
    load_rgb_image(dir / "bad.png");
    FAIL();
  } catch (const ImageError& e) {
    EXPECT_NE(std::string(e.what()).find("bad.png: cannot decode image"), std::string::npos);
  }
  EXPECT_THROW(load_rgb_image(dir / "missing.png"), ImageError);
}

TEST(ImagePreprocess, LoadsPngAsRgb) {
  auto dir = testing::make_temp_dir("image");
  cv::Mat bgr(8, 8, CV_8UC3, cv::Scalar(1, 2, 3));  // OpenCV writes BGR
  cv::imwrite((dir / "x.png").string(), bgr);
  EXPECT_EQ(load_rgb_image(dir / "x.png").at<cv::Vec3b>(0, 0), cv::Vec3b(3, 2, 1));
}

}  // namespace
}  // namespace crossgait::data
