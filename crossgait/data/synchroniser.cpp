#include "crossgait/data/synchroniser.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <sstream>

namespace crossgait::data {

std::string SyncReport::summary() const {
  std::ostringstream out;
  out << imu_messages << " IMU, " << joint_messages << " " << joint_message_name;
  auto note = [&](uint64_t n, const char* what) {
    if (n) out << "; " << n << " " << what;
  };
  note(imu_non_finite, "IMU samples with NaN/Inf dropped");
  note(joint_non_finite, "joint samples with NaN/Inf dropped");
  note(joint_missing_effort, "joint states without effort dropped");
  note(imu_duplicates + joint_duplicates, "duplicate stamps dropped");
  note(imu_out_of_order + joint_out_of_order, "out-of-order stamps (re-sorted)");
  note(gaps, "gaps");
  return out.str();
}

std::vector<std::string> channel_names(const std::vector<std::string>& joint_names, const std::string& prefix) {
  std::vector<std::string> names = {"acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z"};
  for (const auto& j : joint_names) names.push_back(prefix + j);
  return names;
}

ProprioceptionTrack::ProprioceptionTrack(SyncOptions options) : options_(std::move(options)) {
  joint_names_ = options_.joint_order;
}

void ProprioceptionTrack::add_imu(const ImuSample& s) {
  ++report_.imu_messages;
  std::vector<double> v = {s.linear_acceleration[0], s.linear_acceleration[1],
                           s.linear_acceleration[2], s.angular_velocity[0],
                           s.angular_velocity[1],    s.angular_velocity[2]};
  accept(imu_, s.stamp, std::move(v), report_.imu_non_finite, report_.imu_out_of_order);
}

void ProprioceptionTrack::add_joints(const JointStateSample& s) {
  ++report_.joint_messages;
  if (joint_names_.empty()) joint_names_ = s.names;  // the first message fixes the order
  std::vector<double> v(joint_names_.size());
  bool complete = s.effort.size() == s.names.size() && !s.effort.empty();
  for (size_t j = 0; complete && j < joint_names_.size(); ++j) {
    auto it = std::find(s.names.begin(), s.names.end(), joint_names_[j]);
    if (it == s.names.end()) {
      complete = false;
    } else {
      v[j] = s.effort[static_cast<size_t>(it - s.names.begin())];
    }
  }
  if (!complete) {
    ++report_.joint_missing_effort;
    return;
  }
  accept(joints_, s.stamp, std::move(v), report_.joint_non_finite, report_.joint_out_of_order);
}

void ProprioceptionTrack::accept(Stream& stream, double stamp, std::vector<double>&& values,
                                 uint64_t& non_finite, uint64_t& out_of_order) {
  if (!std::isfinite(stamp) ||
      !std::all_of(values.begin(), values.end(), [](double x) { return std::isfinite(x); })) {
    ++non_finite;
    return;
  }
  if (stamp < stream.last_added) ++out_of_order;
  stream.last_added = stamp;
  stream.t.push_back(stamp);
  stream.values.push_back(std::move(values));
}

void ProprioceptionTrack::sort_and_dedupe(Stream& s, uint64_t& duplicates) {
  std::vector<size_t> order(s.t.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return s.t[a] < s.t[b]; });
  Stream sorted;
  for (size_t i : order) {
    if (!sorted.t.empty() && s.t[i] == sorted.t.back()) {
      ++duplicates;
      continue;
    }
    sorted.t.push_back(s.t[i]);
    sorted.values.push_back(std::move(s.values[i]));
  }
  s = std::move(sorted);
}

void ProprioceptionTrack::finish() {
  sort_and_dedupe(imu_, report_.imu_duplicates);
  sort_and_dedupe(joints_, report_.joint_duplicates);
  for (const Stream* s : {&imu_, &joints_}) {
    for (size_t i = 1; i < s->t.size(); ++i) {
      if (s->t[i] - s->t[i - 1] > options_.max_gap_s) ++report_.gaps;
    }
  }
  if (!imu_.t.empty() && !joints_.t.empty()) {
    start_ = std::max(imu_.t.front(), joints_.t.front());
    end_ = std::min(imu_.t.back(), joints_.t.back());
  }
  finished_ = true;
}

bool ProprioceptionTrack::sample(const Stream& s, double t, double* out) const {
  if (s.t.empty() || t < s.t.front() || t > s.t.back()) return false;
  auto hi = static_cast<size_t>(std::lower_bound(s.t.begin(), s.t.end(), t) - s.t.begin());
  if (s.t[hi] == t) {
    std::copy(s.values[hi].begin(), s.values[hi].end(), out);
    return true;
  }
  const size_t lo = hi - 1;
  const double dt = s.t[hi] - s.t[lo];
  if (dt > options_.max_gap_s) return false;
  interpolate_sample(s.t[lo], s.values[lo].data(), s.t[hi], s.values[hi].data(), t,
                     s.values[lo].size(), out);
  return true;
}

bool ProprioceptionTrack::window_ending_at(double t, float* out) const {
  const int n = options_.window, channels = this->channels();
  std::vector<double> row(static_cast<size_t>(channels));
  for (int k = 0; k < n; ++k) {
    const double tk = t - (n - 1 - k) / options_.rate_hz;
    if (!sample(imu_, tk, row.data()) || !sample(joints_, tk, row.data() + 6)) return false;
    for (int c = 0; c < channels; ++c) out[c * n + k] = static_cast<float>(row[static_cast<size_t>(c)]);
  }
  return true;
}

std::vector<std::vector<double>> ProprioceptionTrack::resample(double from, double to) const {
  const int channels = this->channels();
  std::vector<std::vector<double>> series(static_cast<size_t>(channels));
  std::vector<double> row(static_cast<size_t>(channels));
  from = std::max(from, start_);
  to = std::min(to, end_);
  for (int64_t k = 0; from + k / options_.rate_hz <= to; ++k) {  // indexed: no drift
    const double t = from + k / options_.rate_hz;
    if (!sample(imu_, t, row.data()) || !sample(joints_, t, row.data() + 6)) continue;
    for (int c = 0; c < channels; ++c) series[static_cast<size_t>(c)].push_back(row[static_cast<size_t>(c)]);
  }
  return series;
}

}  // namespace crossgait::data
