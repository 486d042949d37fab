// libFuzzer target: any bytes as a recording (ROS 1 bag or MCAP, picked by content, as import
// does). Every topic the file claims is read with the type it claims, so that the fuzzer reaches
// the message decoders and not just the topic check. Bad input must end in RecordingError.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "crossgait/data/recording.h"
#include "crossgait/util/fuzz_input.h"

namespace {

bool has(std::string_view types, std::string_view type) { return types.find(type) != std::string_view::npos; }

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace crossgait::data;
  crossgait::util::FuzzInputFile file(data, size);
  try {
    auto reader = open_recording(file.path());
    TopicNames names{"", "", "", ""};
    for (const auto& topic : reader->topics()) {
      if (has(topic.type, "Image")) names.camera = topic.name;  // Image or CompressedImage
      if (has(topic.type, "Imu")) names.imu = topic.name;
      if (has(topic.type, "JointState")) names.joints = topic.name;
      if (has(topic.type, "Vector3Stamped")) names.gait = topic.name;
    }
    size_t messages = 0;
    RecordingVisitor visitor;
    visitor.on_camera = [&](CameraFrame&& frame) { messages += static_cast<size_t>(frame.rgb.total() > 0); };
    visitor.on_imu = [&](const ImuSample&) { ++messages; };
    visitor.on_joints = [&](const JointStateSample& s) { messages += s.effort.size() > 0; };
    visitor.on_gait = [&](const GaitSample&) { ++messages; };
    reader->read(names, visitor);
  } catch (const RecordingError&) {
  }
  return 0;
}
