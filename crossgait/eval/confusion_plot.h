// The confusion matrix as a picture: rows the true terrain, columns the predicted one, each cell
// its count (and its share of the row), coloured white to dark blue by that share.
#pragma once

#include <cstdint>
#include <filesystem>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace crossgait::eval {

// A BGR image; the title may hold several lines ('\n', ASCII: OpenCV's fonts have no other
// characters). std::invalid_argument if the matrix is not classes x classes.
cv::Mat render_confusion_matrix(const std::vector<std::vector<int64_t>>& confusion,
                                const std::vector<std::string>& classes, const std::string& title);

// The colour of a cell whose row share is `fraction` (0: white, 1: dark blue; BGR).
cv::Scalar confusion_colour(double fraction);

}  // namespace crossgait::eval
