// The hand-made window features against numpy: the statistics by their textbook formulas and the
// band powers from numpy's FFT (an implementation independent of OpenCV's DFT).
#include "crossgait/eval/window_features.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <random>
#include <sstream>

#include "crossgait/testing/test_support.h"

namespace crossgait::eval {
namespace {

TEST(WindowFeatures, MatchNumpyStatisticsAndFftBandPowers) {
  const int n = 3, channels = 4, samples = 100;
  const double rate = 25;
  std::mt19937_64 rng(7);
  std::normal_distribution<float> noise(0, 1);
  std::vector<float> x(static_cast<size_t>(n * channels * samples));
  for (int w = 0; w < n; ++w) {
    for (int c = 0; c < channels; ++c) {
      for (int t = 0; t < samples; ++t) {
        // A tone in one band per channel over noise and an offset, so every band is exercised.
        const double f = 0.5 + 2.2 * c;
        x[static_cast<size_t>((w * channels + c) * samples + t)] =
            static_cast<float>(0.3 * w + std::sin(2 * M_PI * f * t / rate) + 0.2 * noise(rng));
      }
    }
  }
  const auto ours = window_features(x.data(), n, channels, samples, rate);
  ASSERT_EQ(ours.size(), static_cast<size_t>(n * channels * kFeaturesPerChannel));

  const auto dir = testing::make_temp_dir("window_features");
  {
    std::ofstream out(dir / "x.txt");
    out.precision(9);
    for (float v : x) out << v << "\n";
  }
  std::ofstream(dir / "ref.py") <<
      "import sys, numpy as np\n"
      "n, c, t, rate = 3, 4, 100, 25.0\n"
      "x = np.loadtxt(sys.argv[1]).astype(np.float32).astype(np.float64).reshape(n, c, t)\n"
      "edges = [0.25, 1.0, 3.0, 6.0, rate / 2]\n"
      "freq = np.fft.rfftfreq(t, 1 / rate)\n"
      "for w in range(n):\n"
      "    for k in range(c):\n"
      "        s = x[w, k]\n"
      "        p = np.abs(np.fft.rfft(s)) ** 2 / t ** 2\n"
      "        f = [s.mean(), s.std(), s.min(), s.max(), np.abs(np.diff(s)).mean()]\n"
      "        for b in range(4):\n"
      "            hi = (freq <= edges[b + 1]) if b == 3 else (freq < edges[b + 1])\n"
      "            f.append(np.log(1e-12 + p[(freq >= edges[b]) & hi].sum()))\n"
      "        print(' '.join(repr(v) for v in f))\n";
  std::istringstream reference(testing::run_python(dir / "ref.py", {(dir / "x.txt").string()}));
  for (size_t i = 0; i < ours.size(); ++i) {
    double expected = 0;
    ASSERT_TRUE(reference >> expected) << "numpy printed fewer values than " << ours.size();
    EXPECT_NEAR(ours[i], expected, 1e-9 * std::max(1.0, std::abs(expected))) << "feature " << i % kFeaturesPerChannel
                                                                              << " of channel " << i / kFeaturesPerChannel;
  }
  // The tone of channel 2 (4.9 Hz) lies in the 3-6 Hz band: that band holds most of its power.
  const double* f = ours.data() + 2 * kFeaturesPerChannel;
  for (int b = 0; b < kFeatureBands; ++b) {
    if (b != 2) {
      EXPECT_LT(f[5 + b], f[5 + 2]) << "band " << b;
    }
  }
}

}  // namespace
}  // namespace crossgait::eval
