// What the ROS 1 and the ROS 2 node report alike, free of either middleware: the counters, the
// health sentence and diagnostic level, the diagnostics' key/value list (the same keys on both,
// docs/ros.md) and the tick log (a CSV line per tick, written to `<file>.partial` and renamed at
// a clean stop).
#pragma once

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "crossgait/runtime/engine.h"

namespace crossgait::rosnode {

// What the node counted itself, beside the engine's EngineStats.
struct NodeCounters {
  uint64_t camera_messages = 0;
  uint64_t raw_images = 0, compressed_images = 0;  // converted and handed to the engine
  uint64_t frames_unusable = 0;   // camera messages that could not be converted to RGB
  uint64_t imu_messages = 0, joint_messages = 0;
  uint64_t joints_malformed = 0;  // effort count differs from the name count: dropped
};

// diagnostic_msgs/DiagnosticStatus levels (the same numbers in ROS 1 and ROS 2).
enum class DiagnosticLevel : uint8_t { kOk = 0, kWarn = 1, kError = 2, kStale = 3 };

// Degraded but driving the safe gait is WARN; a model that gives non-finite output is ERROR.
DiagnosticLevel diagnostic_level(runtime::Health health);
const char* health_sentence(runtime::Health health);

// The diagnostics' values; `last` is null before the first tick.
std::vector<std::pair<std::string, std::string>> diagnostic_values(const runtime::EngineStats& stats,
                                                                   const NodeCounters& counters,
                                                                   const runtime::TickOutput* last,
                                                                   double control_rate_hz);

// The tick log: `file`.partial while the node runs (whole lines, so a crash leaves a readable
// file), renamed to `file` by close(). An empty path: no log.
class TickLog {
 public:
  // std::runtime_error naming the file when it cannot be written.
  explicit TickLog(std::filesystem::path file);
  ~TickLog();
  TickLog(const TickLog&) = delete;
  TickLog& operator=(const TickLog&) = delete;
  // One tick: its output and the proprioception the engine had been handed before it.
  void write(const runtime::TickOutput& out, const NodeCounters& counters, double imu_last_stamp,
             double joints_last_stamp);
  // Flushes and renames; returns an error message, or "" (also when there is no log).
  std::string close();

 private:
  std::filesystem::path file_, partial_;
  std::FILE* log_ = nullptr;
};

}  // namespace crossgait::rosnode
