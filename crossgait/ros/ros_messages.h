// The roscpp message types the node publishes, instantiated with the allocator of
// data/ros1_messages.h (C++20: std::allocator<void> is gone, so roscpp's defaults do not compile),
// for the node, its test and its soak alike.
#pragma once

#include <diagnostic_msgs/DiagnosticArray.h>
#include <std_msgs/String.h>

#include <optional>
#include <string>

#include "crossgait/data/ros1_messages.h"

namespace crossgait::rosnode {

using RosAlloc = data::ros1::Allocator<void>;
using DiagnosticArray = diagnostic_msgs::DiagnosticArray_<RosAlloc>;
using DiagnosticStatus = diagnostic_msgs::DiagnosticStatus_<RosAlloc>;
using KeyValue = diagnostic_msgs::KeyValue_<RosAlloc>;
using StringMsg = std_msgs::String_<RosAlloc>;

// The value of `key` in the first status of a diagnostics message; nullopt if absent.
inline std::optional<std::string> diagnostic_value(const DiagnosticArray& d, const std::string& key) {
  if (d.status.empty()) return std::nullopt;
  for (const auto& kv : d.status[0].values) {
    if (data::ros1::from_ros(kv.key) == key) return data::ros1::from_ros(kv.value);
  }
  return std::nullopt;
}

}  // namespace crossgait::rosnode
