#include "crossgait/data/csv_recording.h"

#include <csv.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <sstream>

namespace crossgait::data {

std::string CsvFileReport::summary() const {
  std::ostringstream out;
  out << file << ": " << rows << " rows";
  if (truncated_last_line) out << "; its last line was cut short and dropped";
  if (repeated_times) out << "; " << repeated_times << " repeated times (first at line " << first_repeated_line << ")";
  if (backward_times) out << "; " << backward_times << " times going backwards (first at line " << first_backward_line << ")";
  return out.str();
}

namespace {

std::string trim(std::string s) {
  const auto is_space = [](unsigned char c) { return std::isspace(c) != 0; };
  s.erase(s.begin(), std::find_if_not(s.begin(), s.end(), is_space));
  s.erase(std::find_if_not(s.rbegin(), s.rend(), is_space).base(), s.end());
  return s;
}

// libcsv hands over fields and row ends through C callbacks; this collects them per row.
struct RowCollector {
  std::vector<std::string> fields;
  std::vector<std::vector<std::string>> rows;  // finished rows since the last drain
  std::vector<bool> terminated;                // false: the row ended at the end of the file

  static void on_field(void* text, size_t length, void* self) {
    static_cast<RowCollector*>(self)->fields.emplace_back(text ? static_cast<const char*>(text) : "", text ? length : 0);
  }
  static void on_row_end(int terminator, void* self) {
    auto* c = static_cast<RowCollector*>(self);
    c->rows.push_back(std::move(c->fields));
    c->terminated.push_back(terminator != -1);
    c->fields.clear();
  }
};

// A cell as a number: empty or "nan" is NaN (dropped and counted downstream); text is an error.
double parse_cell(const std::string& cell, const std::string& where) {
  const std::string t = trim(cell);
  if (t.empty()) return std::numeric_limits<double>::quiet_NaN();
  errno = 0;
  char* end = nullptr;
  const double x = std::strtod(t.c_str(), &end);
  if (end != t.c_str() + t.size()) {
    throw RecordingError(where + ": '" + t + "' is not a number");
  }
  return x;  // ERANGE: +-inf or a denormal, caught as non-finite later where it matters
}

}  // namespace

CsvFileReport read_csv_stream(const CsvStream& stream,
                              const std::function<void(double, const std::vector<double>&)>& row) {
  CsvFileReport report;
  report.file = stream.file.string();
  std::ifstream in(stream.file, std::ios::binary);
  if (!in) throw RecordingError(stream.file.string() + ": cannot open the CSV file (does it exist? is it readable?)");

  csv_parser parser;
  if (csv_init(&parser, CSV_APPEND_NULL) != 0) throw RecordingError(stream.file.string() + ": out of memory");
  csv_set_delim(&parser, static_cast<unsigned char>(stream.delimiter));
  struct Free {
    csv_parser* p;
    ~Free() { csv_free(p); }
  } free_parser{&parser};

  RowCollector collector;
  std::vector<size_t> column_index;  // position of time, then of each wanted column
  size_t header_fields = 0;
  uint64_t line = 0;
  double last_time = -std::numeric_limits<double>::infinity();
  bool have_time = false;
  std::vector<double> values(stream.columns.size());

  const auto handle = [&](std::vector<std::string>& fields, bool terminated, uint64_t at_line) {
    const std::string here = stream.file.string() + ":" + std::to_string(at_line);
    if (column_index.empty()) {  // the header
      for (auto& f : fields) f = trim(f);
      header_fields = fields.size();
      std::string list;
      for (const auto& f : fields) list += (list.empty() ? "" : ", ") + f;
      const auto find = [&](const std::string& name) {
        const auto it = std::find(fields.begin(), fields.end(), name);
        if (it == fields.end()) {
          throw RecordingError(here + ": no column '" + name + "' in the header (it has: " + list +
                               "); the manifest names the columns of " + stream.file.filename().string() +
                               " (see docs/data.md, 'Logs that are not ROS bags')");
        }
        return static_cast<size_t>(it - fields.begin());
      };
      column_index.push_back(find(stream.time));
      for (const auto& c : stream.columns) column_index.push_back(find(c));
      return;
    }
    if (fields.size() != header_fields) {
      if (!terminated && fields.size() < header_fields) {  // the logger stopped mid-line
        ++report.truncated_last_line;
        return;
      }
      throw RecordingError(here + ": " + std::to_string(fields.size()) + " fields where the header has " +
                           std::to_string(header_fields) + " (a wrong delimiter, or a broken row?)");
    }
    const auto cell = [&](size_t k, const std::string& name) {
      return parse_cell(fields[column_index[k]], here + ", column '" + name + "'");
    };
    const double t = cell(0, stream.time);
    if (!std::isfinite(t)) {
      throw RecordingError(here + ", column '" + stream.time + "': the time is empty or not finite");
    }
    for (size_t k = 0; k < stream.columns.size(); ++k) values[k] = cell(k + 1, stream.columns[k]);
    ++report.rows;
    if (have_time && t == last_time) {
      if (!report.repeated_times++) report.first_repeated_line = at_line;
    } else if (have_time && t < last_time) {
      if (!report.backward_times++) report.first_backward_line = at_line;
    }
    last_time = std::max(last_time, t);
    have_time = true;
    row(t, values);
  };
  const auto drain = [&] {
    for (size_t r = 0; r < collector.rows.size(); ++r) handle(collector.rows[r], collector.terminated[r], line);
    collector.rows.clear();
    collector.terminated.clear();
  };

  std::string text;
  while (std::getline(in, text)) {
    ++line;
    if (!in.eof()) text += '\n';  // a last line without a newline ends at csv_fini
    if (csv_parse(&parser, text.data(), text.size(), RowCollector::on_field, RowCollector::on_row_end, &collector) !=
        text.size()) {
      throw RecordingError(stream.file.string() + ":" + std::to_string(line) + ": " +
                           csv_strerror(csv_error(&parser)));
    }
    drain();
  }
  csv_fini(&parser, RowCollector::on_field, RowCollector::on_row_end, &collector);
  drain();
  if (column_index.empty()) throw RecordingError(stream.file.string() + ": empty CSV file (no header line)");
  if (report.rows == 0) throw RecordingError(stream.file.string() + ": no data rows after the header");
  return report;
}

std::vector<CsvFileReport> read_csv_recording(const CsvRecording& recording, const RecordingVisitor& visitor) {
  if (recording.imu.columns.size() != 6) {
    throw RecordingError(recording.imu.file.string() + ": the IMU needs 3 acceleration and 3 gyroscope columns, " +
                         std::to_string(recording.imu.columns.size()) + " given");
  }
  if (recording.proprio.columns.empty()) {
    throw RecordingError(recording.proprio.file.string() + ": no proprioceptive channels named");
  }
  std::vector<CsvFileReport> reports;

  // Unit checks: what a walking or driving robot's IMU reads in SI units.
  double gravity_sum = 0, max_rate = 0;
  uint64_t n = 0;
  std::vector<double> times;
  auto imu_report = read_csv_stream(recording.imu, [&](double t, const std::vector<double>& v) {
    ImuSample s{t, {v[0], v[1], v[2]}, {v[3], v[4], v[5]}};
    if (std::all_of(v.begin(), v.end(), [](double x) { return std::isfinite(x); })) {
      gravity_sum += std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
      max_rate = std::max({max_rate, std::abs(v[3]), std::abs(v[4]), std::abs(v[5])});
      ++n;
    }
    if (times.size() < 100000) times.push_back(t);
    if (visitor.on_imu) visitor.on_imu(s);
  });
  const auto& c = recording.imu.columns;
  if (n > 0) {
    const double mean_g = gravity_sum / static_cast<double>(n);
    char text[400];
    if (mean_g > 0.5 && mean_g < 1.5) {
      std::snprintf(text, sizeof text,
                    "%s: columns %s, %s, %s: the mean acceleration is %.2f, near 1: in g? crossgait expects m/s^2 "
                    "(multiply by 9.81)",
                    recording.imu.file.string().c_str(), c[0].c_str(), c[1].c_str(), c[2].c_str(), mean_g);
      imu_report.warnings.push_back(text);
    } else if (mean_g < 5 || mean_g > 15) {
      std::snprintf(text, sizeof text,
                    "%s: columns %s, %s, %s: the mean acceleration is %.2f m/s^2, where gravity alone gives 9.81: "
                    "check the units (m/s^2 expected, gravity included)",
                    recording.imu.file.string().c_str(), c[0].c_str(), c[1].c_str(), c[2].c_str(), mean_g);
      imu_report.warnings.push_back(text);
    }
    // 35 rad/s (2000 deg/s) is the full scale of common MEMS gyroscopes: more is deg/s.
    if (max_rate > 35) {
      std::snprintf(text, sizeof text,
                    "%s: columns %s, %s, %s: the angular velocity reaches %.1f, beyond any gyroscope's range in "
                    "rad/s: in deg/s? crossgait expects rad/s (multiply by pi/180 = 0.01745)",
                    recording.imu.file.string().c_str(), c[3].c_str(), c[4].c_str(), c[5].c_str(), max_rate);
      imu_report.warnings.push_back(text);
    }
  }
  if (times.size() >= 3) {
    std::vector<double> dt;
    for (size_t i = 1; i < times.size(); ++i) dt.push_back(std::abs(times[i] - times[i - 1]));
    std::nth_element(dt.begin(), dt.begin() + static_cast<long>(dt.size() / 2), dt.end());
    const double median = dt[dt.size() / 2];
    if (median > 1 || (median > 0 && median < 1e-5)) {
      char text[300];
      std::snprintf(text, sizeof text,
                    "%s: column %s: the median time step is %g: the time column must be in seconds "
                    "(milliseconds or nanoseconds?)",
                    recording.imu.file.string().c_str(), recording.imu.time.c_str(), median);
      imu_report.warnings.push_back(text);
    }
  }
  reports.push_back(std::move(imu_report));

  JointStateSample sample;
  sample.names = recording.proprio.columns;
  reports.push_back(read_csv_stream(recording.proprio, [&](double t, const std::vector<double>& v) {
    sample.stamp = t;
    sample.effort = v;
    if (visitor.on_joints) visitor.on_joints(sample);
  }));
  return reports;
}

}  // namespace crossgait::data
