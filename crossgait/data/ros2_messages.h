// ROS 2 messages in CDR (cdr.h), as rosbag2 stores them and DDS carries them, decoded into the
// recording samples (recording.h). Each decoder reads the message's fields in their ROS 2
// layout (builtin_interfaces/Time stamps) and throws CdrError for a malformed message.
#pragma once

#include <cstdint>
#include <span>

#include "crossgait/data/cdr.h"
#include "crossgait/data/recording.h"

namespace crossgait::data::ros2 {

using Bytes = std::span<const uint8_t>;

// sensor_msgs/msg/Imu: angular velocity and linear acceleration (orientation is ignored).
ImuSample decode_imu(Bytes message);
// sensor_msgs/msg/JointState: names and efforts (effort empty or one per name).
JointStateSample decode_joint_state(Bytes message);
// geometry_msgs/msg/Vector3Stamped: x = step height, y = hip splay (m).
GaitSample decode_gait(Bytes message);
// sensor_msgs/msg/Image (the encodings raw_image_to_rgb accepts) and CompressedImage (PNG, JPEG).
CameraFrame decode_image(Bytes message);
CameraFrame decode_compressed_image(Bytes message);

}  // namespace crossgait::data::ros2
