#include "crossgait/data/ros1_bag_writer.h"

#include <rosbag/bag.h>
#include <rosbag/exceptions.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <cmath>
#include <exception>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>
#include <system_error>
#include <utility>
#include <vector>

#include "crossgait/data/ros1_messages.h"
#include "crossgait/util/atomic_file.h"
#include "crossgait/util/check.h"

namespace crossgait::data {
namespace {

namespace fs = std::filesystem;
ros::Time to_ros_time(double stamp) {
  try {
    return ros1::to_ros_time(stamp);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("Ros1BagWriter: ") + e.what());
  }
}

}  // namespace

struct Ros1BagWriter::Impl {
  fs::path path;
  fs::path temporary;
  rosbag::Bag bag;
  bool open = false;
  int uncaught_at_start = 0;

  template <class Msg>
  void write(const std::string& topic, const ros::Time& stamp, const Msg& msg) {
    CROSSGAIT_DEMAND(open, "Ros1BagWriter: a write after close()");
    if (topic.empty()) throw std::invalid_argument("Ros1BagWriter: empty topic name");
    // rosbag refuses log time 0, a legal header stamp.
    const ros::Time log_time = stamp < ros::TIME_MIN ? ros::TIME_MIN : stamp;
    try {
      bag.write(topic, log_time, msg);
    } catch (const ros::Exception& e) {
      throw RecordingError(temporary.string() + ": writing topic '" + topic + "': " + e.what());
    }
  }

  // Without the rename: the temporary file is deleted.
  void discard() noexcept {
    open = false;
    try {
      bag.close();
    } catch (...) {  // the file goes anyway
    }
    std::error_code ec;
    fs::remove(temporary, ec);
  }
};

Ros1BagWriter::Ros1BagWriter(const fs::path& path, BagCompression compression)
    : impl_(std::make_unique<Impl>()) {
  impl_->path = path;
  impl_->temporary = path.string() + ".tmp-" + std::to_string(::getpid());
  impl_->uncaught_at_start = std::uncaught_exceptions();
  try {
    impl_->bag.open(impl_->temporary.string(), rosbag::bagmode::Write);
    switch (compression) {
      case BagCompression::kNone:
        impl_->bag.setCompression(rosbag::compression::Uncompressed);
        break;
      case BagCompression::kBz2:
        impl_->bag.setCompression(rosbag::compression::BZ2);
        break;
      case BagCompression::kLz4:
        impl_->bag.setCompression(rosbag::compression::LZ4);
        break;
    }
  } catch (const ros::Exception& e) {
    throw RecordingError(impl_->temporary.string() + ": cannot create the bag: " + e.what());
  }
  impl_->open = true;
}

Ros1BagWriter::~Ros1BagWriter() {
  if (!impl_->open) return;
  if (std::uncaught_exceptions() > impl_->uncaught_at_start) {
    impl_->discard();
    return;
  }
  try {
    close();
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
  }
}

void Ros1BagWriter::write_camera(const std::string& topic, const CameraFrame& frame,
                                 bool compressed_png) {
  const cv::Mat& rgb = frame.rgb;
  if (rgb.type() != CV_8UC3 || rgb.empty()) {
    throw std::invalid_argument("Ros1BagWriter: topic '" + topic +
                                "': camera frames must be non-empty 8-bit 3-channel RGB");
  }
  const ros::Time stamp = to_ros_time(frame.stamp);
  if (compressed_png) {
    ros1::CompressedImage msg;
    msg.header.stamp = stamp;
    msg.format = "rgb8; png compressed bgr8";
    cv::Mat bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);  // imencode expects BGR
    std::vector<uint8_t> png;
    if (!cv::imencode(".png", bgr, png)) {
      throw RecordingError(impl_->temporary.string() + ": topic '" + topic +
                           "': PNG encoding failed");
    }
    msg.data.assign(png.begin(), png.end());
    impl_->write(topic, stamp, msg);
    return;
  }
  ros1::Image msg;
  msg.header.stamp = stamp;
  msg.height = static_cast<uint32_t>(rgb.rows);
  msg.width = static_cast<uint32_t>(rgb.cols);
  msg.encoding = "rgb8";
  msg.is_bigendian = 0;
  msg.step = msg.width * 3;
  msg.data.resize(size_t{msg.step} * msg.height);
  // Row by row: the Mat may be a view with its own row stride.
  for (int y = 0; y < rgb.rows; ++y) {
    const uint8_t* row = rgb.ptr<uint8_t>(y);
    std::copy(row, row + msg.step, msg.data.begin() + static_cast<ptrdiff_t>(y) * msg.step);
  }
  impl_->write(topic, stamp, msg);
}

void Ros1BagWriter::write_imu(const std::string& topic, const ImuSample& sample) {
  to_ros_time(sample.stamp);  // the range check, with this writer's name
  const ros1::Imu msg = ros1::to_ros(sample);
  impl_->write(topic, msg.header.stamp, msg);
}

void Ros1BagWriter::write_joints(const std::string& topic, const JointStateSample& sample) {
  if (!sample.effort.empty() && sample.effort.size() != sample.names.size()) {
    throw std::invalid_argument("Ros1BagWriter: topic '" + topic +
                                "': " + std::to_string(sample.effort.size()) + " efforts for " +
                                std::to_string(sample.names.size()) + " joint names");
  }
  to_ros_time(sample.stamp);
  const ros1::JointState msg = ros1::to_ros(sample);
  impl_->write(topic, msg.header.stamp, msg);
}

void Ros1BagWriter::write_gait(const std::string& topic, double stamp, double step_height,
                               double hip_splay) {
  ros1::Vector3Stamped msg;
  msg.header.stamp = to_ros_time(stamp);
  msg.vector.x = step_height;
  msg.vector.y = hip_splay;
  msg.vector.z = 0;
  impl_->write(topic, msg.header.stamp, msg);
}

void Ros1BagWriter::close() {
  Impl& d = *impl_;
  if (!d.open) return;
  try {
    d.bag.close();  // writes the index
  } catch (const ros::Exception& e) {
    d.discard();
    throw RecordingError(d.temporary.string() + ": cannot finish the bag: " + e.what());
  }
  d.open = false;
  try {
    util::commit_file(d.temporary, d.path);
  } catch (const util::FileWriteError& e) {
    throw RecordingError(e.what());
  }
}

const fs::path& Ros1BagWriter::path() const { return impl_->path; }

const fs::path& Ros1BagWriter::temporary_path() const { return impl_->temporary; }

}  // namespace crossgait::data
