// Recordings exported as CSV files, one per sensor, each at its own rate: an IMU file (a time
// column in seconds, three accelerometer and three gyroscope columns) and a file of other
// proprioceptive channels (motor currents, wheel speeds, joint efforts: any named columns).
// The manifest maps the columns (manifest.h); the importer resamples them as it does a bag's.
//
// Bad input: a missing file or column, a cell that is not a number or a row with another
// field count is a RecordingError naming the file, the line and the column. A last line cut
// short (the logger stopped mid-write) is dropped and counted. Empty or NaN cells become
// non-finite samples, which the importer drops and counts. Times that repeat or go backwards are
// counted with the first line where it happened (the importer sorts and de-duplicates them).
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "crossgait/data/recording.h"

namespace crossgait::data {

// Which columns of one CSV file hold what. `time` is in seconds (any origin, shared by the
// files of one recording).
struct CsvStream {
  std::filesystem::path file;  // absolute
  std::string time = "time";
  std::vector<std::string> columns;  // IMU: acc x, y, z, then gyro x, y, z (m/s^2, rad/s)
  char delimiter = ',';
};

struct CsvRecording {
  CsvStream imu;      // 6 columns
  CsvStream proprio;  // any number >= 1, named as the dataset's channels
};

// What reading one file found, for the import report.
struct CsvFileReport {
  std::string file;
  uint64_t rows = 0;              // data rows read (after the header)
  uint64_t truncated_last_line = 0;
  uint64_t repeated_times = 0, backward_times = 0;
  uint64_t first_repeated_line = 0, first_backward_line = 0;  // 1-based, 0: none
  std::vector<std::string> warnings;  // implausible units, each naming the file and column
  std::string summary() const;
};

// Streams the data rows of one CSV file: row(time, values in the order of stream.columns).
CsvFileReport read_csv_stream(const CsvStream& stream,
                              const std::function<void(double, const std::vector<double>&)>& row);

// Reads both files of a recording into the visitor's on_imu and on_joints (the proprioceptive
// columns arrive as a JointStateSample whose names are the column names). Checks the units a
// wrong export gets wrong: a gyroscope in deg/s, an accelerometer in g, a time column not in
// seconds, and warns (CsvFileReport::warnings).
std::vector<CsvFileReport> read_csv_recording(const CsvRecording& recording, const RecordingVisitor& visitor);

}  // namespace crossgait::data
