// The per-stage metrics file <run>/<stage>/metrics.csv: one line per training step ("train") and
// per epoch's validation ("val"), flushed line by line so a crash loses nothing already logged.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace crossgait::train {

// The header line of metrics.csv, without the newline.
inline constexpr const char* kMetricsHeader = "epoch,step,split,loss,lr,samples_per_s,seconds";

struct MetricsRow {
  int epoch = 0;
  int64_t step = 0;   // global optimiser step (for "val": the step at the end of the epoch)
  std::string split;  // "train" or "val" (letters, digits, '_' or '-')
  double loss = 0;
  double lr = 0;
  double samples_per_s = 0;
  double seconds = 0;  // since the stage started
};

// One CSV line for `row`, newline included; numbers in the shortest form that reads back
// exactly (std::to_chars), NaN/Inf as nan/inf. std::invalid_argument for a bad split name.
std::string format_metrics_row(const MetricsRow& row);

class MetricsLog {
 public:
  // Opens `csv` for appending (creating its folder). The file is first rewritten atomically
  // (temporary file, then rename) keeping only the rows with epoch <= keep_through_epoch: a
  // resumed run passes the last completed epoch so the interrupted epoch's rows go; -1 starts
  // fresh. A torn last line is dropped; a malformed one is std::runtime_error (see read_metrics).
  MetricsLog(const std::filesystem::path& csv, int keep_through_epoch);
  ~MetricsLog();
  MetricsLog(const MetricsLog&) = delete;
  MetricsLog& operator=(const MetricsLog&) = delete;
  MetricsLog(MetricsLog&& other) noexcept;
  MetricsLog& operator=(MetricsLog&& other) noexcept;

  // Writes one line with a single write(2), so it reaches the OS at once (a kill -9 loses
  // nothing; a power cut may still lose what the OS had not yet stored).
  void append(const MetricsRow& row);

  // The rows kept from an earlier run when opening (e.g. to continue `seconds` on resume).
  const std::vector<MetricsRow>& kept() const { return kept_; }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
  std::vector<MetricsRow> kept_;
  int fd_ = -1;
};

// All complete rows of a metrics.csv. A last line without its newline (a crash mid-write) is
// ignored; a wrong header or a malformed line is std::runtime_error naming file:line and the fault.
std::vector<MetricsRow> read_metrics(const std::filesystem::path& csv);

}  // namespace crossgait::train
