// Proprioception of one recording resampled to a fixed rate, and the 18 x window windows that
// end at each camera frame (acc xyz, gyro xyz, then the joint efforts;
// docs/design-decisions.md).
#pragma once

#include <map>
#include <string>
#include <vector>

#include "crossgait/data/recording.h"

namespace crossgait::data {

struct SyncOptions {
  double rate_hz = 25;       // resampling rate
  int window = 100;          // samples per window (4 s at 25 Hz)
  double max_gap_s = 0.25;   // a longer silence of either stream breaks windows across it
  std::vector<std::string> joint_order;  // empty: the order of the first joint-state message
};

// What the data looked like, for the import report. Samples with NaN/Inf, duplicate stamps or
// stamps going backwards are dropped and counted, never used.
struct SyncReport {
  uint64_t imu_messages = 0, joint_messages = 0;
  uint64_t imu_non_finite = 0, joint_non_finite = 0;
  uint64_t imu_duplicates = 0, joint_duplicates = 0;
  uint64_t imu_out_of_order = 0, joint_out_of_order = 0;
  uint64_t joint_missing_effort = 0;  // messages with no (or too few) effort values
  uint64_t gaps = 0;                  // silences longer than max_gap_s, either stream
  // What a proprioceptive sample is in the source: a ROS joint-state message, or a CSV row.
  std::string joint_message_name = "joint-state messages";
  std::string summary() const;
};

class ProprioceptionTrack {
 public:
  explicit ProprioceptionTrack(SyncOptions options);

  void add_imu(const ImuSample& sample);
  void add_joints(const JointStateSample& sample);
  // Sorts and checks the streams; call once after the last add.
  void finish();

  int channels() const { return 6 + static_cast<int>(joint_names_.size()); }
  const std::vector<std::string>& joint_names() const { return joint_names_; }
  // First and last stamps at which both streams have data (s).
  double start() const { return start_; }
  double end() const { return end_; }

  // Fills out[channel * window + k] with the window whose last sample is at `t` (linear
  // interpolation); false if any of its times falls outside the data or inside a gap.
  bool window_ending_at(double t, float* out) const;

  // The whole covered span [from, to] resampled, channel-major: [channels][samples].
  std::vector<std::vector<double>> resample(double from, double to) const;

  const SyncReport& report() const { return report_; }

 private:
  struct Stream {
    std::vector<double> t;
    std::vector<std::vector<double>> values;  // per sample
    double last_added = -1e300;
  };
  // Interpolates stream s at time t into out[0..n); false if t is outside or in a gap.
  bool sample(const Stream& s, double t, double* out) const;
  void sort_and_dedupe(Stream& s, uint64_t& duplicates);
  // Appends a sample, or counts it as non-finite and drops it; counts stamps going backwards.
  void accept(Stream& stream, double stamp, std::vector<double>&& values, uint64_t& non_finite,
              uint64_t& out_of_order);

  SyncOptions options_;
  std::vector<std::string> joint_names_;
  Stream imu_, joints_;
  double start_ = 0, end_ = 0;
  bool finished_ = false;
  SyncReport report_;
};

// Linear interpolation between samples (t0, v0) and (t1, v1) at t, n values: the one formula of
// the dataset's windows and the runtime engine's, so both give the same numbers.
inline void interpolate_sample(double t0, const double* v0, double t1, const double* v1, double t,
                               size_t n, double* out) {
  const double w = (t - t0) / (t1 - t0);
  for (size_t c = 0; c < n; ++c) out[c] = (1 - w) * v0[c] + w * v1[c];
}

// The canonical channel names: acc_x ... gyro_z, then <prefix><joint> (bags: effort/<joint>;
// CSV recordings: the column names as they are).
std::vector<std::string> channel_names(const std::vector<std::string>& joint_names,
                                       const std::string& prefix = "effort/");

}  // namespace crossgait::data
