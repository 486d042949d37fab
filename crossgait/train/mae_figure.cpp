#include "crossgait/train/mae_figure.h"

#include <unistd.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "crossgait/models/vit_mae.h"
#include "crossgait/train/training_data.h"
#include "crossgait/util/atomic_file.h"

namespace crossgait::train {

namespace {

// [3, S, S] ImageNet-normalised -> 8-bit BGR for OpenCV, scaled to `side`.
cv::Mat to_bgr(const torch::Tensor& chw, int side) {
  const auto mean = torch::tensor({0.485f, 0.456f, 0.406f}).view({3, 1, 1});
  const auto std = torch::tensor({0.229f, 0.224f, 0.225f}).view({3, 1, 1});
  auto rgb = ((chw * std + mean).clamp(0, 1) * 255).round().to(torch::kUInt8).permute({1, 2, 0}).contiguous();
  cv::Mat image(static_cast<int>(rgb.size(0)), static_cast<int>(rgb.size(1)), CV_8UC3, rgb.data_ptr<uint8_t>());
  cv::Mat bgr, scaled;
  cv::cvtColor(image, bgr, cv::COLOR_RGB2BGR);
  cv::resize(bgr, scaled, cv::Size(side, side), 0, 0, cv::INTER_NEAREST);
  return scaled;
}

}  // namespace

void save_mae_reconstructions(const torch::Tensor& images, const torch::Tensor& pred,
                              const torch::Tensor& mask, const VisionConfig& config,
                              const std::filesystem::path& png) {
  torch::NoGradGuard no_grad;
  const int p = config.patch_size;
  const auto target = models::patchify(images, p);  // [N, L, p*p*3]
  auto recon = pred;
  if (config.norm_pix_loss) {
    const auto mean = target.mean(-1, true);
    const auto var = target.var(-1, /*unbiased=*/true, /*keepdim=*/true);
    recon = pred * (var + 1e-6).sqrt() + mean;
  }
  const auto m = mask.unsqueeze(-1);
  const auto grey = torch::zeros_like(target);  // 0 in normalised units: ImageNet's mean colour
  const auto masked = models::unpatchify(target * (1 - m) + grey * m, p);
  const auto reconstruction = models::unpatchify(recon, p);
  const auto pasted = models::unpatchify(target * (1 - m) + recon * m, p);
  const int side = std::max(112, config.image_size);
  const int header = 28;
  const int n = static_cast<int>(images.size(0));
  cv::Mat canvas(header + n * side, 4 * side, CV_8UC3, cv::Scalar(255, 255, 255));
  const char* titles[] = {"original", "masked", "predicted", "pred.+visible"};
  for (int c = 0; c < 4; ++c) {
    cv::putText(canvas, titles[c], cv::Point(c * side + 6, 19), cv::FONT_HERSHEY_SIMPLEX, 0.45,
                cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  for (int i = 0; i < n; ++i) {
    const torch::Tensor columns[] = {images[i], masked[i], reconstruction[i], pasted[i]};
    for (int c = 0; c < 4; ++c) {
      to_bgr(columns[c].cpu(), side).copyTo(canvas(cv::Rect(c * side, header + i * side, side, side)));
    }
  }
  const std::filesystem::path tmp = png.string() + ".tmp-" + std::to_string(::getpid()) + ".png";
  if (!cv::imwrite(tmp.string(), canvas)) throw TrainingError(png.string() + ": cannot write");
  util::commit_file(tmp, png);
}

}  // namespace crossgait::train
