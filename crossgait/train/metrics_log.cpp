#include "crossgait/train/metrics_log.h"
#include "crossgait/util/atomic_file.h"
#include "crossgait/util/check.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <charconv>
#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string_view>
#include <system_error>

namespace crossgait::train {

namespace {

constexpr const char* kFieldNames[] = {"epoch", "step",          "split",  "loss",
                                       "lr",    "samples_per_s", "seconds"};
constexpr size_t kFields = std::size(kFieldNames);

bool valid_split(std::string_view s) {
  if (s.empty()) return false;
  for (char c : s) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '_' || c == '-';
    if (!ok) return false;
  }
  return true;
}

template <typename T>
void put_number(std::string& out, T value) {
  char buf[64];
  auto [end, ec] = std::to_chars(buf, buf + sizeof buf, value);  // shortest exact form
  out.append(buf, end);
}

std::string errno_text() { return std::strerror(errno); }

// One complete line of the file and where it is, for error messages.
struct Line {
  std::string_view text;
  size_t number;  // 1-based
};

// The complete lines of `text` (the torn tail after the last newline is left out).
std::vector<Line> complete_lines(std::string_view text) {
  std::vector<Line> lines;
  size_t start = 0, number = 1;
  for (size_t nl = text.find('\n'); nl != std::string_view::npos; nl = text.find('\n', start)) {
    auto line = text.substr(start, nl - start);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);  // edited on Windows
    lines.push_back({line, number++});
    start = nl + 1;
  }
  return lines;
}

template <typename T>
bool parse_number(std::string_view field, T& value) {
  auto [end, ec] = std::from_chars(field.data(), field.data() + field.size(), value);
  return ec == std::errc() && end == field.data() + field.size();
}

MetricsRow parse_row(const std::filesystem::path& csv, const Line& line) {
  auto fail = [&](const std::string& what) {
    return std::runtime_error(csv.string() + ":" + std::to_string(line.number) + ": " + what +
                              " (repair or delete that line)");
  };
  std::string_view fields[kFields];
  size_t n = 0, start = 0;
  while (true) {
    const size_t comma = line.text.find(',', start);
    const auto field =
        line.text.substr(start, comma == std::string_view::npos ? comma : comma - start);
    if (n < kFields) fields[n] = field;
    ++n;
    if (comma == std::string_view::npos) break;
    start = comma + 1;
  }
  if (n != kFields) {
    throw fail(line.text.empty() ? std::string("empty line")
                                 : std::to_string(n) + " fields, expected " +
                                       std::to_string(kFields) + " (" + kMetricsHeader + ")");
  }
  auto bad = [&](size_t i, const char* kind) {
    return fail("field " + std::to_string(i + 1) + " (" + kFieldNames[i] + ") is '" +
                std::string(fields[i]) + "', not " + kind);
  };
  MetricsRow row;
  if (!parse_number(fields[0], row.epoch) || row.epoch < 0) throw bad(0, "an integer >= 0");
  if (!parse_number(fields[1], row.step) || row.step < 0) throw bad(1, "an integer >= 0");
  if (!valid_split(fields[2])) throw bad(2, "a split name (train, val)");
  row.split = std::string(fields[2]);
  double* numbers[] = {&row.loss, &row.lr, &row.samples_per_s, &row.seconds};
  for (size_t i = 3; i < kFields; ++i) {
    if (!parse_number(fields[i], *numbers[i - 3])) throw bad(i, "a number");
  }
  return row;
}

std::string read_file(const std::filesystem::path& csv) {
  std::ifstream in(csv, std::ios::binary);
  if (!in) throw std::runtime_error(csv.string() + ": cannot open the metrics file");
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

struct Parsed {
  std::vector<MetricsRow> rows;
  std::vector<std::string_view> lines;  // the text of each row's line, into the file's text
};

Parsed parse_metrics(const std::filesystem::path& csv, std::string_view text) {
  const auto lines = complete_lines(text);
  if (lines.empty()) {
    throw std::runtime_error(csv.string() + ": no header line (expected '" + kMetricsHeader +
                             "'): delete the file or open the log with keep_through_epoch -1");
  }
  if (lines[0].text != kMetricsHeader) {
    throw std::runtime_error(csv.string() + ":1: header is '" + std::string(lines[0].text) +
                             "', expected '" + kMetricsHeader +
                             "' (not a crossgait metrics file: move it away or start fresh)");
  }
  Parsed parsed;
  for (size_t i = 1; i < lines.size(); ++i) {
    parsed.rows.push_back(parse_row(csv, lines[i]));
    parsed.lines.push_back(lines[i].text);
  }
  return parsed;
}

void write_all(int fd, std::string_view bytes, const std::filesystem::path& file) {
  while (!bytes.empty()) {
    const ssize_t n = ::write(fd, bytes.data(), bytes.size());
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) throw std::runtime_error(file.string() + ": cannot write: " + errno_text());
    bytes.remove_prefix(static_cast<size_t>(n));
  }
}

}  // namespace

std::string format_metrics_row(const MetricsRow& row) {
  if (!valid_split(row.split)) {
    throw std::invalid_argument("metrics row: split '" + row.split +
                                "' must be a name of letters, digits, '_' or '-' (train, val)");
  }
  std::string line;
  put_number(line, row.epoch);
  line += ',';
  put_number(line, row.step);
  line += ',';
  line += row.split;
  for (double v : {row.loss, row.lr, row.samples_per_s, row.seconds}) {
    line += ',';
    put_number(line, v);
  }
  line += '\n';
  return line;
}

MetricsLog::MetricsLog(const std::filesystem::path& csv, int keep_through_epoch) : path_(csv) {
  if (csv.has_parent_path()) std::filesystem::create_directories(csv.parent_path());
  std::string contents = std::string(kMetricsHeader) + "\n";
  if (keep_through_epoch >= 0 && std::filesystem::exists(csv)) {
    const std::string text = read_file(csv);
    const Parsed old = parse_metrics(csv, text);
    for (size_t i = 0; i < old.rows.size(); ++i) {
      if (old.rows[i].epoch > keep_through_epoch) continue;
      kept_.push_back(old.rows[i]);
      contents.append(old.lines[i]).push_back('\n');  // verbatim: already exact
    }
  }
  // Replace atomically: a crash here leaves either the old file or the new one, never half.
  util::write_file_atomically(csv, contents);
  fd_ = ::open(csv.c_str(), O_WRONLY | O_APPEND | O_CLOEXEC);
  if (fd_ < 0)
    throw std::runtime_error(csv.string() + ": cannot open for appending: " + errno_text());
}

MetricsLog::~MetricsLog() {
  if (fd_ >= 0) ::close(fd_);
}

MetricsLog::MetricsLog(MetricsLog&& other) noexcept
    : path_(std::move(other.path_)), kept_(std::move(other.kept_)), fd_(other.fd_) {
  other.fd_ = -1;
}

MetricsLog& MetricsLog::operator=(MetricsLog&& other) noexcept {
  if (this != &other) {
    if (fd_ >= 0) ::close(fd_);
    path_ = std::move(other.path_);
    kept_ = std::move(other.kept_);
    fd_ = other.fd_;
    other.fd_ = -1;
  }
  return *this;
}

void MetricsLog::append(const MetricsRow& row) {
  CROSSGAIT_DEMAND(fd_ >= 0, "MetricsLog::append on a moved-from log");
  write_all(fd_, format_metrics_row(row), path_);
}

std::vector<MetricsRow> read_metrics(const std::filesystem::path& csv) {
  const std::string text = read_file(csv);
  return parse_metrics(csv, text).rows;
}

}  // namespace crossgait::train
