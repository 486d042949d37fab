#include "crossgait/train/metrics_log.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <csignal>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>

#include "crossgait/testing/test_support.h"

namespace crossgait::train {
namespace {

void write_text(const std::filesystem::path& file, const std::string& text) {
  std::ofstream(file, std::ios::binary) << text;
}

bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

std::string error_of(const std::filesystem::path& csv) {
  try {
    read_metrics(csv);
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "(no error)";
}

const std::string kHeader = std::string(kMetricsHeader) + "\n";

TEST(MetricsLog, LinesAreTheHeaderFieldsInShortestExactForm) {
  EXPECT_EQ(kHeader, "epoch,step,split,loss,lr,samples_per_s,seconds\n");
  EXPECT_EQ(format_metrics_row({1, 10, "train", 0.1, 0.0001, 250.5, 3}),
            "1,10,train,0.1,1e-04,250.5,3\n");
  EXPECT_EQ(format_metrics_row(
                {0, 0, "val", std::nan(""), std::numeric_limits<double>::infinity(), 0, -0.0}),
            "0,0,val,nan,inf,0,-0\n");
  EXPECT_EQ(format_metrics_row({3, 4, "val", -std::nan(""), 1, 1, 1}), "3,4,val,-nan,1,1,1\n");
  EXPECT_THROW(format_metrics_row({0, 0, "tr,ain", 1, 1, 1, 1}), std::invalid_argument);
  EXPECT_THROW(format_metrics_row({0, 0, "", 1, 1, 1, 1}), std::invalid_argument);
}

TEST(MetricsLog, ValuesRoundTripExactly) {
  auto dir = testing::make_temp_dir("metrics");
  const auto csv = dir / "mae" / "metrics.csv";  // the folder is created
  const double awkward[] = {0.1 + 0.2,
                            1.0 / 3,
                            1e-300,
                            5e-324 /* smallest denormal */,
                            std::numeric_limits<double>::max(),
                            -2.5e17,
                            123456789.123456789};
  std::vector<MetricsRow> rows;
  for (size_t i = 0; i < std::size(awkward); ++i) {
    rows.push_back({static_cast<int>(i), int64_t{1} << 40 | static_cast<int64_t>(i),
                    i % 2 ? "val" : "train", awkward[i], awkward[(i + 1) % std::size(awkward)],
                    awkward[(i + 2) % std::size(awkward)], awkward[(i + 3) % std::size(awkward)]});
  }
  rows.push_back({7, 8, "train", std::nan(""), -std::numeric_limits<double>::infinity(), 0, 1});
  // 0/0 on x86 is a NaN with the sign bit set: written "-nan", read back as NaN.
  rows.push_back({8, 9, "val", -std::nan(""), 1, 1, 1});
  {
    MetricsLog log(csv, -1);
    EXPECT_TRUE(log.kept().empty());
    for (const auto& r : rows) log.append(r);
  }
  const auto back = read_metrics(csv);
  ASSERT_EQ(back.size(), rows.size());
  for (size_t i = 0; i < rows.size(); ++i) {
    SCOPED_TRACE(i);
    EXPECT_EQ(back[i].epoch, rows[i].epoch);
    EXPECT_EQ(back[i].step, rows[i].step);
    EXPECT_EQ(back[i].split, rows[i].split);
    EXPECT_TRUE(same_bits(back[i].lr, rows[i].lr)) << back[i].lr;
    EXPECT_TRUE(same_bits(back[i].samples_per_s, rows[i].samples_per_s));
    EXPECT_TRUE(same_bits(back[i].seconds, rows[i].seconds));
    if (std::isnan(rows[i].loss)) {
      EXPECT_TRUE(std::isnan(back[i].loss));
    } else {
      EXPECT_TRUE(same_bits(back[i].loss, rows[i].loss)) << back[i].loss;
    }
  }
  std::filesystem::remove_all(dir);
}

TEST(MetricsLog, ReopeningKeepsRowsThroughTheGivenEpoch) {
  auto dir = testing::make_temp_dir("metrics");
  const auto csv = dir / "metrics.csv";
  {
    MetricsLog log(csv, -1);
    for (int epoch = 0; epoch <= 2; ++epoch) {
      log.append({epoch, 10 * epoch + 5, "train", 1.0 / (epoch + 1), 0.001, 100, 1.5 * epoch});
      log.append({epoch, 10 * epoch + 10, "val", 2.0 / (epoch + 1), 0.001, 0, 1.5 * epoch + 1});
    }
  }
  // Resume after epoch 1 completed: epoch 2 was interrupted, its rows go.
  MetricsLog log(csv, 1);
  ASSERT_EQ(log.kept().size(), 4u);
  EXPECT_EQ(log.kept().back().epoch, 1);
  EXPECT_EQ(log.kept().back().split, "val");
  EXPECT_EQ(log.kept().back().seconds, 2.5);
  EXPECT_EQ(testing::read_text(csv), kHeader +
                            "0,5,train,1,0.001,100,0\n"
                            "0,10,val,2,0.001,0,1\n"
                            "1,15,train,0.5,0.001,100,1.5\n"
                            "1,20,val,1,0.001,0,2.5\n");
  log.append({2, 25, "train", 0.25, 0.0005, 90, 4});
  const auto rows = read_metrics(csv);
  ASSERT_EQ(rows.size(), 5u);
  EXPECT_EQ(rows[4].epoch, 2);
  EXPECT_EQ(rows[4].lr, 0.0005);
  // keep_through_epoch 0 keeps only epoch 0; -1 starts fresh.
  EXPECT_EQ(MetricsLog(csv, 0).kept().size(), 2u);
  EXPECT_EQ(read_metrics(csv).size(), 2u);
  EXPECT_TRUE(MetricsLog(csv, -1).kept().empty());
  EXPECT_EQ(testing::read_text(csv), kHeader);
  // No temporary files are left behind.
  int files = 0;
  for ([[maybe_unused]] const auto& f : std::filesystem::directory_iterator(dir)) ++files;
  EXPECT_EQ(files, 1);
  std::filesystem::remove_all(dir);
}

TEST(MetricsLog, TornLastLineIsIgnoredAndDroppedOnReopen) {
  auto dir = testing::make_temp_dir("metrics");
  const auto csv = dir / "metrics.csv";
  // A crash mid-write: the last line has no newline (its digits may be cut short).
  write_text(csv, kHeader + "0,1,train,0.5,0.001,100,0.25\n0,2,train,0.4,0.0");
  auto rows = read_metrics(csv);
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(rows[0].step, 1);
  {
    MetricsLog log(csv, 0);
    EXPECT_EQ(log.kept().size(), 1u);
    log.append({0, 2, "train", 0.4, 0.001, 100, 0.5});  // on its own line, not after the fragment
  }
  EXPECT_EQ(testing::read_text(csv), kHeader + "0,1,train,0.5,0.001,100,0.25\n0,2,train,0.4,0.001,100,0.5\n");
  // A torn header alone means no header.
  write_text(csv, "epoch,st");
  EXPECT_NE(error_of(csv).find("no header line"), std::string::npos) << error_of(csv);
  std::filesystem::remove_all(dir);
}

TEST(MetricsLog, MalformedLinesNameFileLineAndFault) {
  auto dir = testing::make_temp_dir("metrics");
  const auto csv = dir / "metrics.csv";
  const std::string good = "0,1,train,0.5,0.001,100,0.25\n";
  const std::string where = csv.string() + ":3: ";
  write_text(csv, kHeader + good + "0,2,train,abc,0.001,100,0.5\n");
  EXPECT_NE(error_of(csv).find(where + "field 4 (loss) is 'abc', not a number"), std::string::npos)
      << error_of(csv);
  write_text(csv, kHeader + good + "0,2,train,0.5,0.001\n");
  EXPECT_NE(error_of(csv).find(where + "5 fields, expected 7"), std::string::npos) << error_of(csv);
  write_text(csv, kHeader + good + "1.5,2,train,0.5,0.001,100,0.5\n");
  EXPECT_NE(error_of(csv).find(where + "field 1 (epoch) is '1.5', not an integer"),
            std::string::npos)
      << error_of(csv);
  write_text(csv, kHeader + good + "1,-2,train,0.5,0.001,100,0.5\n");
  EXPECT_NE(error_of(csv).find(where + "field 2 (step) is '-2'"), std::string::npos)
      << error_of(csv);
  write_text(csv, kHeader + good + "1,2,,0.5,0.001,100,0.5\n");
  EXPECT_NE(error_of(csv).find(where + "field 3 (split) is ''"), std::string::npos)
      << error_of(csv);
  write_text(csv, kHeader + good + "1,2,val,0.5,0.001,100,0.5 \n");  // trailing space
  EXPECT_NE(error_of(csv).find(where + "field 7 (seconds)"), std::string::npos) << error_of(csv);
  write_text(csv, kHeader + good + "\n" + good);
  EXPECT_NE(error_of(csv).find(where + "empty line"), std::string::npos) << error_of(csv);
  write_text(csv, "step,loss\n1,2\n");
  EXPECT_NE(error_of(csv).find(csv.string() + ":1: header is 'step,loss'"), std::string::npos)
      << error_of(csv);
  // Reopening to resume reports the same fault instead of silently dropping data.
  EXPECT_THROW(MetricsLog(csv, 3), std::runtime_error);
  EXPECT_NE(error_of(dir / "absent.csv").find("absent.csv: cannot open"), std::string::npos);
  // Windows line ends are accepted.
  write_text(csv, std::string(kMetricsHeader) + "\r\n0,1,val,0.5,0.001,100,0.25\r\n");
  EXPECT_EQ(read_metrics(csv).size(), 1u);
  std::filesystem::remove_all(dir);
}

TEST(MetricsLog, EachAppendReachesTheFileAtOnceEvenIfKilled) {
  auto dir = testing::make_temp_dir("metrics");
  const auto csv = dir / "metrics.csv";
  MetricsLog log(csv, -1);
  log.append({0, 1, "train", 0.5, 0.001, 100, 0.25});
  EXPECT_EQ(read_metrics(csv).size(), 1u);  // visible while the log is still open
  EXPECT_THROW(log.append({0, 2, "bad split", 0.5, 0.001, 100, 0.25}), std::invalid_argument);
  EXPECT_EQ(read_metrics(csv).size(), 1u);

  // A child logs three rows and is killed with SIGKILL (no destructors, no exit handlers).
  const auto killed = dir / "killed.csv";
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    MetricsLog child_log(killed, -1);
    for (int i = 0; i < 3; ++i)
      child_log.append({0, i, "train", 1.0 / (i + 1), 0.001, 100, 1.0 * i});
    ::kill(::getpid(), SIGKILL);
    ::_exit(0);  // not reached
  }
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL);
  const auto rows = read_metrics(killed);
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[2].loss, 1.0 / 3);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace crossgait::train
