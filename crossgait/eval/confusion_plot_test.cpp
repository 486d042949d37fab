// The confusion-matrix picture: each cell is filled with the colour of its row share.
#include "crossgait/eval/confusion_plot.h"

#include <gtest/gtest.h>

namespace crossgait::eval {
namespace {

int64_t pixels_of(const cv::Mat& image, const cv::Scalar& colour) {
  const cv::Vec3b want(static_cast<uchar>(std::lround(colour[0])), static_cast<uchar>(std::lround(colour[1])),
                       static_cast<uchar>(std::lround(colour[2])));
  int64_t n = 0;
  for (int y = 0; y < image.rows; ++y) {
    for (int x = 0; x < image.cols; ++x) n += image.at<cv::Vec3b>(y, x) == want;
  }
  return n;
}

TEST(EvalConfusionPlot, FillsEachCellWithItsRowShare) {
  // Row shares: 0.75, 0.25 / 0, 1.
  const cv::Mat image = render_confusion_matrix({{3, 1}, {0, 4}}, {"grass", "sand"}, "title\nsecond line");
  ASSERT_EQ(image.type(), CV_8UC3);
  const int64_t cell = 90 * 90;  // 560 / 2 clamped to 90 px
  // Most of a cell keeps its fill (the text covers a little of it).
  for (double share : {0.75, 0.25, 1.0}) {
    const auto n = pixels_of(image, confusion_colour(share));
    EXPECT_GT(n, cell / 2) << share;
    EXPECT_LT(n, cell) << share;
  }
  EXPECT_EQ(confusion_colour(0.0), cv::Scalar(255, 255, 255));
  EXPECT_EQ(confusion_colour(1.0), cv::Scalar(107, 48, 8));
  EXPECT_THROW(render_confusion_matrix({{1, 2}}, {"a", "b"}, "t"), std::invalid_argument);
  EXPECT_THROW(render_confusion_matrix({{1}, {2}}, {"a", "b"}, "t"), std::invalid_argument);
}

}  // namespace
}  // namespace crossgait::eval
