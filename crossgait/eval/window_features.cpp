#include "crossgait/eval/window_features.h"

#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>

#include "crossgait/util/check.h"

namespace crossgait::eval {

std::vector<double> window_features(const float* windows, int64_t n, int channels, int samples, double rate_hz) {
  CROSSGAIT_DEMAND(channels > 0 && samples > 1 && rate_hz > 0, "window_features: empty windows or no rate");
  std::vector<double> out(static_cast<size_t>(n) * static_cast<size_t>(channels) * kFeaturesPerChannel);
  cv::Mat series(1, samples, CV_64F), spectrum;
  const double nyquist = rate_hz / 2;
  for (int64_t w = 0; w < n; ++w) {
    for (int c = 0; c < channels; ++c) {
      const float* x = windows + (w * channels + c) * samples;
      double* f = out.data() + (w * channels + c) * kFeaturesPerChannel;
      double sum = 0, lo = x[0], hi = x[0], diff = 0;
      for (int t = 0; t < samples; ++t) {
        sum += x[t];
        lo = std::min<double>(lo, x[t]);
        hi = std::max<double>(hi, x[t]);
        if (t > 0) diff += std::abs(static_cast<double>(x[t]) - x[t - 1]);
        series.at<double>(0, t) = x[t];
      }
      const double mean = sum / samples;
      double sq = 0;
      for (int t = 0; t < samples; ++t) sq += (x[t] - mean) * (x[t] - mean);
      f[0] = mean;
      f[1] = std::sqrt(sq / samples);
      f[2] = lo;
      f[3] = hi;
      f[4] = diff / (samples - 1);
      // OpenCV's packed real DFT (CCS): bin 0, then re/im pairs, the Nyquist bin last for even n.
      cv::dft(series, spectrum, 0);
      const double* s = spectrum.ptr<double>(0);
      double power[kFeatureBands] = {};
      for (int k = 1; k <= samples / 2; ++k) {
        const double re = s[2 * k - 1];
        const double im = (2 * k < samples) ? s[2 * k] : 0.0;
        const double freq = k * rate_hz / samples;
        for (int b = 0; b < kFeatureBands; ++b) {
          const double top = b + 1 < kFeatureBands ? kFeatureBandEdgesHz[b + 1] : nyquist;
          const bool last = b + 1 == kFeatureBands;
          if (freq >= kFeatureBandEdgesHz[b] && (freq < top || (last && freq <= top))) {
            power[b] += (re * re + im * im) / (static_cast<double>(samples) * samples);
          }
        }
      }
      for (int b = 0; b < kFeatureBands; ++b) f[5 + b] = std::log(1e-12 + power[b]);
    }
  }
  return out;
}

}  // namespace crossgait::eval
