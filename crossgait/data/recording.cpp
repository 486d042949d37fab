#include "crossgait/data/recording.h"

#include <fstream>
#include <string>
#include <string_view>
#include <system_error>

#include "crossgait/data/mcap_reader.h"
#include "crossgait/data/ros1_bag_reader.h"

namespace crossgait::data {

std::unique_ptr<RecordingReader> open_recording(const std::filesystem::path& file) {
  std::error_code ec;
  if (std::filesystem::is_directory(file, ec)) {
    // rosbag2 records into a directory: the MCAP or SQLite file is inside.
    throw RecordingError(file.string() +
                         ": is a directory; for a ROS 2 bag, open the .mcap file inside it");
  }
  std::ifstream in(file, std::ios::binary);
  if (!in) throw RecordingError(file.string() + ": cannot open for reading");
  // By content, not extension: both formats are often renamed or left as *.active.
  std::string head(16, '\0');
  in.read(head.data(), static_cast<std::streamsize>(head.size()));
  head.resize(static_cast<size_t>(in.gcount()));
  const auto starts_with = [&](std::string_view magic) { return head.rfind(magic, 0) == 0; };

  // Every "#ROSBAG V" goes to the bag reader, which names the version it does not support.
  if (starts_with("#ROSBAG V")) return std::make_unique<Ros1BagReader>(file);
  if (starts_with(std::string_view("\x89MCAP0\r\n", 8))) {
    return std::make_unique<McapRecordingReader>(file);
  }
  std::string hint;
  if (starts_with(std::string_view("SQLite format 3\0", 16))) {
    hint = " This is a ROS 2 SQLite (.db3) bag: convert it to MCAP with `ros2 bag convert`.";
  } else if (head.empty()) {
    hint = " The file is empty.";
  }
  throw RecordingError(file.string() +
                       ": not a supported recording; supported are ROS 1 bags (format V2.0, "
                       "starting \"#ROSBAG V2.0\") and MCAP files (ROS 2 bags, starting "
                       "\"\\x89MCAP0\\r\\n\")." +
                       hint);
}

}  // namespace crossgait::data
