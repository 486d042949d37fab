#include "crossgait/runtime/proprioception_buffer.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "crossgait/data/synchroniser.h"

namespace crossgait::runtime {

void ProprioceptionBuffer::Ring::push(double stamp, const double* v) {
  const size_t capacity = t.size();
  size_t at;
  if (size < capacity) {
    at = (head + size) % capacity;
    ++size;
  } else {  // full: overwrite the oldest
    at = head;
    head = (head + 1) % capacity;
  }
  t[at] = stamp;
  std::copy(v, v + width, &values[at * width]);
}

ProprioceptionBuffer::ProprioceptionBuffer(std::vector<std::string> joint_names, double rate_hz,
                                           int window, double max_gap_s, double clock_jump_s,
                                           size_t capacity)
    : joint_names_(std::move(joint_names)), rate_hz_(rate_hz), window_(window),
      max_gap_s_(max_gap_s), clock_jump_s_(clock_jump_s), imu_(capacity, 6),
      joints_(capacity, joint_names_.size()), scratch_(joint_names_.size()) {
  if (joint_names_.size() > kMaxJoints) {
    throw std::invalid_argument(std::to_string(joint_names_.size()) + " joints: at most " +
                                std::to_string(kMaxJoints) + " are supported");
  }
}

void ProprioceptionBuffer::clear() {
  imu_.clear();
  joints_.clear();
}

double ProprioceptionBuffer::last_imu() const {
  return imu_.size ? imu_.time(imu_.size - 1) : -std::numeric_limits<double>::infinity();
}

double ProprioceptionBuffer::last_joints() const {
  return joints_.size ? joints_.time(joints_.size - 1) : -std::numeric_limits<double>::infinity();
}

bool ProprioceptionBuffer::admit(Ring& ring, double stamp, const double* values) {
  if (!std::isfinite(stamp) || !std::all_of(values, values + ring.width, [](double x) { return std::isfinite(x); })) {
    ++counters_.non_finite;
    return false;
  }
  if (ring.size) {
    const double last = ring.time(ring.size - 1);
    if (stamp < last - clock_jump_s_) {  // a restarted clock (bag replay, time reset): start over
      ++counters_.clock_jumps;
      clear();
    } else if (stamp <= last) {
      ++counters_.backwards;
      return false;
    }
  }
  ring.push(stamp, values);
  return true;
}

void ProprioceptionBuffer::add_imu(const data::ImuSample& s) {
  const double v[6] = {s.linear_acceleration[0], s.linear_acceleration[1], s.linear_acceleration[2],
                       s.angular_velocity[0],    s.angular_velocity[1],    s.angular_velocity[2]};
  if (admit(imu_, s.stamp, v)) ++counters_.imu_accepted;
}

void ProprioceptionBuffer::add_joints(const data::JointStateSample& s) {
  if (s.effort.size() != s.names.size()) {
    ++counters_.missing_joints;
    return;
  }
  for (size_t j = 0; j < joint_names_.size(); ++j) {
    // Usually the same order every message: try the same index first.
    size_t at = j < s.names.size() && s.names[j] == joint_names_[j]
                    ? j
                    : static_cast<size_t>(std::find(s.names.begin(), s.names.end(), joint_names_[j]) - s.names.begin());
    if (at >= s.names.size()) {
      ++counters_.missing_joints;
      return;
    }
    scratch_[j] = s.effort[at];
  }
  if (admit(joints_, s.stamp, scratch_.data())) ++counters_.joints_accepted;
}

bool ProprioceptionBuffer::sample(const Ring& ring, double t, double* out) const {
  if (ring.size == 0 || t < ring.time(0) || t > ring.time(ring.size - 1)) return false;
  size_t lo = 0, hi = ring.size - 1;  // first index with time >= t
  while (lo < hi) {
    const size_t mid = (lo + hi) / 2;
    if (ring.time(mid) < t) lo = mid + 1; else hi = mid;
  }
  if (ring.time(hi) == t) {
    std::copy(ring.value(hi), ring.value(hi) + ring.width, out);
    return true;
  }
  const double t0 = ring.time(hi - 1), t1 = ring.time(hi);
  if (t1 - t0 > max_gap_s_) return false;
  data::interpolate_sample(t0, ring.value(hi - 1), t1, ring.value(hi), t, ring.width, out);
  return true;
}

bool ProprioceptionBuffer::window_ending_at(double t, float* out) const {
  double row[6 + kMaxJoints];  // on the stack: the tick allocates nothing
  for (int k = 0; k < window_; ++k) {
    const double tk = t - (window_ - 1 - k) / rate_hz_;
    if (!sample(imu_, tk, row) || !sample(joints_, tk, row + 6)) return false;
    for (int c = 0; c < channels(); ++c) out[c * window_ + k] = static_cast<float>(row[c]);
  }
  return true;
}

}  // namespace crossgait::runtime
