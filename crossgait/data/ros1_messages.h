// ROS 1 message types that compile as C++20, and their conversion into our structs (shared by
// the ROS 1 bag reader, the writer's tests and the ROS node; include it only from .cpp files,
// it pulls in the ROS headers).
//
// The generated ROS 1 message headers spell every member type as
// `ContainerAllocator::template rebind<U>::other`, and std::allocator lost `rebind` in C++20, so
// `sensor_msgs::Image` (= Image_<std::allocator<void>>) does not compile here. The message
// templates are instantiated instead with an allocator that still has `rebind`. Only the
// allocator differs: the serialised bytes, type names, MD5 sums and definitions stored in the
// bag are the same as for the stock typedefs.
#pragma once

#include <geometry_msgs/Vector3Stamped.h>
#include <sensor_msgs/CompressedImage.h>
#include <sensor_msgs/Image.h>
#include <sensor_msgs/Imu.h>
#include <sensor_msgs/JointState.h>

#include <cstddef>
#include <cstdint>
#include <memory>
#include <new>
#include <ros/time.h>
#include <string>
#include <string_view>
#include <type_traits>

#include "crossgait/data/recording.h"

namespace crossgait::data::ros1 {

namespace detail {
inline thread_local size_t allocation_limit = SIZE_MAX;  // bytes, per allocation
}  // namespace detail

// While one lives, no message container on this thread may allocate more than `bytes` at once
// (std::bad_alloc instead). ROS 1's deserialiser resizes a vector to the length the message
// claims before reading it, so a damaged length would otherwise allocate gigabytes; a vector of
// N elements needs at least N bytes of message, so a few times the message's size is plenty.
class AllocationLimit {
 public:
  explicit AllocationLimit(size_t bytes) : previous_(detail::allocation_limit) { detail::allocation_limit = bytes; }
  ~AllocationLimit() { detail::allocation_limit = previous_; }
  AllocationLimit(const AllocationLimit&) = delete;
  AllocationLimit& operator=(const AllocationLimit&) = delete;

 private:
  size_t previous_;
};

template <class T>
struct Allocator : std::allocator<T> {
  using value_type = T;
  using is_always_equal = std::true_type;
  template <class U>
  struct rebind {
    using other = Allocator<U>;
  };
  Allocator() noexcept = default;
  template <class U>
  Allocator(const Allocator<U>& /*other*/) noexcept {}  // NOLINT: implicit, like std::allocator
  T* allocate(size_t n) {
    if (n > detail::allocation_limit / sizeof(T)) throw std::bad_alloc();
    return std::allocator<T>::allocate(n);
  }
};

template <class T, class U>
bool operator==(const Allocator<T>& /*a*/, const Allocator<U>& /*b*/) noexcept {
  return true;
}

using Image = sensor_msgs::Image_<Allocator<void>>;
using CompressedImage = sensor_msgs::CompressedImage_<Allocator<void>>;
using Imu = sensor_msgs::Imu_<Allocator<void>>;
using JointState = sensor_msgs::JointState_<Allocator<void>>;
using Vector3Stamped = geometry_msgs::Vector3Stamped_<Allocator<void>>;
using String = std::basic_string<char, std::char_traits<char>, Allocator<char>>;

inline String to_ros(std::string_view s) { return String(s.data(), s.size()); }
inline std::string from_ros(const String& s) { return std::string(s.data(), s.size()); }

inline double to_seconds(const ros::Time& t) { return t.sec + t.nsec * 1e-9; }

// Messages as our structs; stamps are header.stamp in seconds. What cannot be converted is a
// std::invalid_argument saying what is wrong (the caller adds the file or topic and stamp).
ImuSample from_ros(const Imu& msg);
// Effort must be empty or one per name.
JointStateSample from_ros(const JointState& msg);
// Encodings and formats as raw_image_to_rgb / compressed_image_to_rgb (recording.h) accept.
CameraFrame from_ros(const Image& msg);
CameraFrame from_ros(const CompressedImage& msg);
GaitSample from_ros(const Vector3Stamped& msg);

// Seconds as ROS time; std::invalid_argument outside ROS time's range [0, 2^32) s.
ros::Time to_ros_time(double stamp);
// Our samples as messages (header.stamp from the sample's stamp), as a bag or a publisher sends
// them.
Imu to_ros(const ImuSample& sample);
JointState to_ros(const JointStateSample& sample);

}  // namespace crossgait::data::ros1
