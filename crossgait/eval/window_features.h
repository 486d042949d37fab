// The classical baseline of Table I: hand-made features of each proprioceptive window, the
// inputs terrain classifiers used before learned encoders (per-channel statistics and band
// powers, as in the proprioceptive terrain-classification literature). No learning: it shows
// what the time series carry about the terrain, to compare the learned embeddings against.
#pragma once

#include <cstdint>
#include <vector>

namespace crossgait::eval {

// The frequency bands (Hz) whose powers are features; the last ends at the Nyquist frequency.
inline constexpr double kFeatureBandEdgesHz[] = {0.25, 1.0, 3.0, 6.0};
inline constexpr int kFeatureBands = 4;
// Per channel: mean, standard deviation, minimum, maximum, mean absolute first difference, then
// the natural log of the mean power in each band.
inline constexpr int kFeaturesPerChannel = 5 + kFeatureBands;

// Features of windows [n, channels, samples] (row-major floats) sampled at `rate_hz`:
// [n, channels * kFeaturesPerChannel], channel-major. Band power of channel x in [lo, hi):
// log(1e-12 + sum over DFT bins k with lo <= k * rate / samples < hi of |X_k|^2 / samples^2),
// the last band including the Nyquist bin.
std::vector<double> window_features(const float* windows, int64_t n, int channels, int samples, double rate_hz);

}  // namespace crossgait::eval
