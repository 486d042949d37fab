// The last seconds of IMU and joint-effort samples as they arrive on the robot, in fixed-size
// rings (no allocation after construction), and the 25 Hz window ending at a given time, with
// the same interpolation as the dataset's windows (data/synchroniser.h).
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "crossgait/data/recording.h"

namespace crossgait::runtime {

// Why samples were not used (counted for the health report).
struct BufferCounters {
  uint64_t imu_accepted = 0, joints_accepted = 0;
  uint64_t non_finite = 0;         // NaN/Inf in a stamp or value
  uint64_t backwards = 0;          // stamp not after the previous one: dropped
  uint64_t clock_jumps = 0;        // stamp far behind the previous one: buffers restarted
  uint64_t missing_joints = 0;     // a joint-state message without some expected joint's effort
};

class ProprioceptionBuffer {
 public:
  static constexpr size_t kMaxJoints = 64;
  // joint_names: the model's joint order. capacity: samples kept per stream (enough for the
  // window at the sensors' rates, e.g. 4 s at 1 kHz = 4000).
  ProprioceptionBuffer(std::vector<std::string> joint_names, double rate_hz, int window,
                       double max_gap_s, double clock_jump_s, size_t capacity = 8192);

  void add_imu(const data::ImuSample& sample);
  void add_joints(const data::JointStateSample& sample);
  void clear();

  int channels() const { return 6 + static_cast<int>(joint_names_.size()); }
  // Stamp of the newest sample of each stream (-inf when empty).
  double last_imu() const;
  double last_joints() const;
  // Fills out[channel * window + k] (raw units) with the window whose last sample is at t;
  // false if the buffers do not cover it (or it spans a gap longer than max_gap_s).
  bool window_ending_at(double t, float* out) const;

  const BufferCounters& counters() const { return counters_; }

 private:
  struct Ring {
    Ring(size_t capacity, size_t width) : t(capacity), values(capacity * width), width(width) {}
    std::vector<double> t;
    std::vector<double> values;
    size_t width;
    size_t head = 0;  // index of the oldest
    size_t size = 0;
    double time(size_t i) const { return t[(head + i) % t.size()]; }
    const double* value(size_t i) const { return &values[((head + i) % t.size()) * width]; }
    void push(double stamp, const double* v);
    void clear() { head = size = 0; }
  };
  // false: dropped (non-finite or backwards); a clock jump clears both rings first.
  bool admit(Ring& ring, double stamp, const double* values);
  bool sample(const Ring& ring, double t, double* out) const;

  std::vector<std::string> joint_names_;
  double rate_hz_;
  int window_;
  double max_gap_s_, clock_jump_s_;
  Ring imu_, joints_;
  std::vector<double> scratch_;  // one joint row, reused
  BufferCounters counters_;
};

}  // namespace crossgait::runtime
