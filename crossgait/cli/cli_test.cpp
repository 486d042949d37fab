// The command-line tool end to end: info, model summary, mae encode against PyTorch.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <regex>
#include <set>
#include <sstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "crossgait/data/manifest.h"
#include "crossgait/testing/test_support.h"
#include "crossgait/util/npy.h"

namespace crossgait {
namespace {

using testing::run_command;

std::string cli() { return testing::cli_path().string(); }

TEST(Cli, InfoShowsTheBlasBackendThreadsAndCpu) {
  auto r = run_command(cli() + " info");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  // The set-up script makes OpenBLAS (OpenMP build) the libblas.so.3 that LibTorch loads.
  EXPECT_NE(r.output.find("BLAS: OpenBLAS (OpenMP)"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("threads: intra-op"), std::string::npos);
  EXPECT_NE(r.output.find("CPU:"), std::string::npos);
  EXPECT_NE(r.output.find("LibTorch 1."), std::string::npos);
}

TEST(Cli, ModelSummaryCountsTheViTB16EncoderExactly) {
  auto r = run_command(cli() + " model summary --preset paper");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  // Hand count: patch embedding 590,592 + cls 768 + position 151,296 + 12 blocks x 7,087,872
  // + final norm 1,536 = 85,798,656 (the timm ViT-B/16 trunk).
  EXPECT_NE(r.output.find("85798656"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("gait regressor"), std::string::npos);
  // 160*128+128 + 128*64+64 + 64*2+2 = 20,608 + 8,256 + 130 = 28,994.
  EXPECT_NE(r.output.find("28994"), std::string::npos) << r.output;
  auto small = run_command(cli() + " model summary --preset small");
  ASSERT_EQ(small.exit_code, 0) << small.output;
  EXPECT_EQ(small.output.find("85798656"), std::string::npos);
}

// Writes the reference's RGB image as a PNG (OpenCV wants BGR).
std::filesystem::path write_png(const std::filesystem::path& npy) {
  auto image = util::read_npy(npy);
  cv::Mat rgb(static_cast<int>(image.shape[0]), static_cast<int>(image.shape[1]), CV_8UC3);
  std::memcpy(rgb.data, image.data.data(), image.data.size());
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  auto png = npy;
  png.replace_extension(".png");
  cv::imwrite(png.string(), bgr);
  return png;
}

struct EncodeCase {
  double mask_ratio;
  int seed;
};
// How gtest (and so ctest's test names) prints a case: its values, not its bytes.
void PrintTo(const EncodeCase& c, std::ostream* os) { *os << "mask_ratio " << c.mask_ratio << ", seed " << c.seed; }

class MaeEncode : public ::testing::TestWithParam<EncodeCase> {};

TEST_P(MaeEncode, WritesTheTokensPyTorchComputes) {
  auto [ratio, seed] = GetParam();
  auto dir = testing::make_temp_dir("encode");
  auto ckpt = dir / "mae_tiny.pth";
  testing::run_python(testing::source_dir() / "crossgait/models/reference_modules.py",
                      {"encode", ckpt.string(), "--mask-ratio", std::to_string(ratio),
                       "--mask-seed", std::to_string(seed)});
  auto png = write_png(ckpt.string() + ".image.npy");
  std::ofstream(dir / "tiny.yaml") << "vision: {image_size: 32, crop: 32, patch_size: 8, "
                                      "embed_dim: 32, depth: 2, num_heads: 4, "
                                      "decoder_embed_dim: 16, decoder_depth: 1, "
                                      "decoder_num_heads: 2}\n";
  auto out = dir / "tokens.npy";
  auto r = run_command(cli() + " mae encode --config " + (dir / "tiny.yaml").string() +
                       " --checkpoint " + ckpt.string() + " --image " + png.string() +
                       " --mask-ratio " + std::to_string(ratio) + " --seed " +
                       std::to_string(seed) + " --output " + out.string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  auto expected = testing::read_npy_tensor(ckpt.string() + ".tokens.npy");
  auto actual = testing::read_npy_tensor(out);
  EXPECT_EQ(actual.size(0), ratio > 0 ? 1 + 4 : 1 + 16);
  EXPECT_TENSOR_NEAR(actual, expected, 1e-5);
}

// Named by their values (gtest would name them by index and print the struct's bytes, padding
// included, into ctest's names, which then changed from build to build).
INSTANTIATE_TEST_SUITE_P(MaskRatios, MaeEncode,
                         ::testing::Values(EncodeCase{0.75, 0}, EncodeCase{0.75, 3}, EncodeCase{0.0, 0}),
                         [](const ::testing::TestParamInfo<EncodeCase>& info) {
                           return "ratio" + std::to_string(std::lround(100 * info.param.mask_ratio)) + "_seed" +
                                  std::to_string(info.param.seed);
                         });

// Results on stdout, errors on stderr: `crossgait dataset info d.h5 > info.txt` must not hide an
// error in the file, and a script reading stdout must never parse an error as data.
TEST(Cli, ErrorsGoToStderrAndResultsToStdout) {
  const auto dir = testing::make_temp_dir("streams");
  auto r = testing::run_command_streams(cli() + " config show --preset small");
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("vision:"), std::string::npos) << r.out;
  EXPECT_EQ(r.err, "");

  struct Case {
    std::string args, expected;  // the message names the file and the problem
  };
  const auto bag = testing::source_dir() / "crossgait/data/testdata/ros1_bag_four_bytes_changed.bag";
  std::ofstream(dir / "manifest.yaml")
      << "defaults:\n  topics: {camera: /camera/image_raw/compressed, imu: /imu, joints: /joint_states}\n"
      << "recordings:\n  - file: " << bag.string()
      << "\n    terrain: grass\n    gait: {step_height: 0.12, hip_splay: 0.09}\n";
  std::ofstream(dir / "bad.yaml") << "vision: [1\n";
  std::ofstream(dir / "garbage.h5") << "garbage";
  const std::vector<Case> cases = {
      {"import --preset small --manifest " + (dir / "manifest.yaml").string() + " --out " +
           (dir / "d.h5").string(),
       bag.string() + ": corrupt"},
      {"config show --config " + (dir / "bad.yaml").string(), "bad.yaml:2: invalid YAML"},
      {"dataset info " + (dir / "garbage.h5").string(), "garbage.h5: not an HDF5 file"},
      {"import --manifest " + (dir / "manifest.yaml").string() + " --out x.h5 --no-such-option",
       "--no-such-option"},
      {"eval scenarios --methods fixed --out " + (dir / "eval").string() + " --shard 2/2", "'2/2': expected K/N with 0 <= K < N"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.args);
    r = testing::run_command_streams(cli() + " " + c.args);
    EXPECT_NE(r.exit_code, 0);
    EXPECT_EQ(r.out, "");
    EXPECT_NE(r.err.find(c.expected), std::string::npos) << r.err;
  }
  EXPECT_FALSE(std::filesystem::exists(dir / "d.h5"));
  std::filesystem::remove_all(dir);
}

TEST(MaeEncodeErrors, WrongArchitectureNamesTheKeyAndShapes) {
  auto dir = testing::make_temp_dir("encode_err");
  auto ckpt = dir / "mae_tiny.pth";
  testing::run_python(testing::source_dir() / "crossgait/models/reference_modules.py",
                      {"encode", ckpt.string()});
  auto png = write_png(ckpt.string() + ".image.npy");
  // The small preset expects a 192-wide ViT on 112 px: the 32-wide checkpoint must be refused.
  auto r = run_command(cli() + " mae encode --preset small --checkpoint " + ckpt.string() +
                       " --image " + png.string() + " --output " + (dir / "t.npy").string());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("mae_tiny.pth"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("shape"), std::string::npos) << r.output;
  EXPECT_FALSE(std::filesystem::exists(dir / "t.npy"));
  // A corrupt image names the image.
  std::ofstream(dir / "bad.png") << "garbage";
  r = run_command(cli() + " mae encode --preset small --checkpoint " + ckpt.string() +
                  " --image " + (dir / "bad.png").string() + " --output " +
                  (dir / "t.npy").string());
  EXPECT_NE(r.exit_code, 0);
}

// The public mae_pretrain_vit_base.pth layout at full size: an encoder-only ViT-B/16 state dict
// (timm names) under 'model', encoded with --preset paper.
TEST(MaeEncodePaper, LoadsAViTB16EncoderOnlyCheckpoint) {
  auto dir = testing::make_temp_dir("encode_paper");
  auto ckpt = dir / "mae_pretrain_vit_base.pth";
  testing::run_python(testing::source_dir() / "crossgait/models/reference_modules.py",
                      {"encode", ckpt.string(), "--img", "224", "--patch", "16", "--dim", "768",
                       "--depth", "12", "--heads", "12", "--mask-seed", "5"});
  auto png = write_png(ckpt.string() + ".image.npy");
  auto out = dir / "tokens.npy";
  auto r = run_command(cli() + " mae encode --preset paper --checkpoint " + ckpt.string() +
                       " --image " + png.string() + " --mask-ratio 0.75 --seed 5 --output " +
                       out.string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  auto actual = testing::read_npy_tensor(out);
  EXPECT_EQ(actual.sizes(), torch::IntArrayRef({50, 768}));
  EXPECT_TENSOR_NEAR(actual, testing::read_npy_tensor(ckpt.string() + ".tokens.npy"), 1e-5);
}

// What a manifest entry says, its folder left out.
std::string entry_text(const data::RecordingEntry& r) {
  std::ostringstream s;
  s << r.file.filename().string() << " " << r.terrain << " " << r.gait.step_height << "," << r.gait.hip_splay << " "
    << (r.time_range ? std::to_string(r.time_range->first) + "-" + std::to_string(r.time_range->second) : "all") << " "
    << (r.split ? data::split_name(*r.split) : "auto") << (r.gait_cost ? "" : " no-cost");
  return s.str();
}

// The line of `import` that counts windows and recordings, without its timing.
std::string windows_line(const std::string& out) {
  std::smatch m;
  static const std::regex line(R"(: (\d+ windows from \d+ recordings) in )");
  return std::regex_search(out, m, line) ? m[1].str() : "";
}

// Two `sim collect --shard` processes sharing a folder write the same bags (byte for byte) and,
// between their two manifests, the same recordings as one process; import takes both and makes
// the same dataset's windows and labels, and warns when a shard's manifest is left out.
TEST(CliSimCollect, TwoShardProcessesWriteWhatOneProcessWrites) {
  const auto dir = testing::make_temp_dir("sim_shards");
  const std::string collect = cli() + " sim collect --terrains hard,grass --speeds 0.5 --seconds 2.5 --boundary-seconds 6";
  const auto whole = testing::run_command(collect + " --out " + (dir / "whole").string());
  ASSERT_EQ(whole.exit_code, 0) << whole.output;
  const std::string shard = collect + " --out " + (dir / "shards").string() + " --shard ";
  const auto both = testing::run_command(shard + "0/2 > " + (dir / "s0.log").string() + " 2>&1 & a=$!; " + shard +
                                         "1/2 > " + (dir / "s1.log").string() + " 2>&1 & b=$!; wait $a; ra=$?; "
                                         "wait $b; echo \"rc $ra $?\"");
  ASSERT_NE(both.output.find("rc 0 0"), std::string::npos)
      << both.output << testing::read_text(dir / "s0.log") << testing::read_text(dir / "s1.log");
  const auto s0 = dir / "shards" / "manifest.shard0of2.yaml", s1 = dir / "shards" / "manifest.shard1of2.yaml";
  const auto merged = data::merge_manifests({data::load_manifest(s0), data::load_manifest(s1)});
  const auto unsharded = data::load_manifest(dir / "whole" / "manifest.yaml");
  std::multiset<std::string> sharded_entries, unsharded_entries;
  for (const auto& r : merged.recordings) sharded_entries.insert(entry_text(r));
  for (const auto& r : unsharded.recordings) unsharded_entries.insert(entry_text(r));
  EXPECT_EQ(sharded_entries, unsharded_entries);
  EXPECT_GT(unsharded.recordings.size(), 20u);
  for (const auto& r : unsharded.recordings) {
    const auto mine = dir / "shards" / "bags" / r.file.filename();
    EXPECT_EQ(testing::read_text(mine), testing::read_text(r.file)) << mine << " differs from the unsharded walk";
  }
  EXPECT_TRUE(std::filesystem::exists(dir / "shards" / "labels"));  // shard 0's heat maps
  EXPECT_NE(testing::read_text(dir / "s1.log").find("heat maps by shard 0"), std::string::npos);

  const std::string import = cli() + " import --preset small --out ";
  const auto a = testing::run_command_streams(import + (dir / "a.h5").string() + " --manifest " + s0.string() +
                                              " --manifest " + s1.string());
  const auto b = testing::run_command_streams(import + (dir / "b.h5").string() + " --manifest " +
                                              (dir / "whole" / "manifest.yaml").string());
  ASSERT_EQ(a.exit_code, 0) << a.err;
  ASSERT_EQ(b.exit_code, 0) << b.err;
  EXPECT_NE(windows_line(a.out), "");
  EXPECT_EQ(windows_line(a.out), windows_line(b.out));
  ASSERT_NE(a.out.find("gait labels"), std::string::npos) << a.out;
  ASSERT_NE(b.out.find("gait labels"), std::string::npos) << b.out;
  EXPECT_EQ(a.out.substr(a.out.find("gait labels")), b.out.substr(b.out.find("gait labels"))) << "the label table";
  EXPECT_EQ(a.err.find("is not given"), std::string::npos) << a.err;
  const auto half = testing::run_command_streams(import + (dir / "c.h5").string() + " --manifest " + s0.string());
  EXPECT_NE(half.err.find("warning: " + s1.string() + " is not given"), std::string::npos) << half.err;
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace crossgait
