#include "crossgait/testing/test_support.h"

#include <mutex>
#include <cstdlib>
#include <vector>
#include <fstream>
#include <iterator>

#include "crossgait/util/npy.h"

#include <array>
#include <cstring>
#include <atomic>
#include <cstdio>
#include <stdexcept>
#include <unistd.h>

namespace crossgait::testing {

std::filesystem::path source_dir() { return CROSSGAIT_SOURCE_DIR; }

std::filesystem::path cli_path() { return CROSSGAIT_CLI; }

namespace {

// The folders make_temp_dir made, removed when the test process exits (CROSSGAIT_KEEP_TEST_DIRS
// set: kept, to look at). Test runs on a long-lived machine filled its disk with them before.
// Only the process that made them removes them: a forked child that exits must not.
class TempDirs {
 public:
  void add(const std::filesystem::path& dir) {
    std::lock_guard<std::mutex> lock(mutex_);
    dirs_.push_back(dir);
  }
  ~TempDirs() {
    if (::getpid() != owner_ || std::getenv("CROSSGAIT_KEEP_TEST_DIRS")) return;
    for (const auto& dir : dirs_) {
      std::error_code ignored;
      std::filesystem::remove_all(dir, ignored);
    }
  }

 private:
  std::mutex mutex_;
  std::vector<std::filesystem::path> dirs_;
  const pid_t owner_ = ::getpid();
};

TempDirs& temp_dirs() {
  static TempDirs dirs;
  return dirs;
}

}  // namespace

std::filesystem::path make_temp_dir(const std::string& name) {
  static std::atomic<int> counter{0};
  auto dir = std::filesystem::temp_directory_path() /
             ("crossgait_test_" + name + "_" + std::to_string(::getpid()) + "_" +
              std::to_string(counter++));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  temp_dirs().add(dir);
  return dir;
}

static std::string shell_quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) {
    if (c == '\'') {
      out += "'\\''";
    } else {
      out += c;
    }
  }
  return out + "'";
}

CommandResult run_command(const std::string& command) {
  CommandResult result;
  FILE* pipe = ::popen((command + " 2>&1").c_str(), "r");
  if (pipe == nullptr) throw std::runtime_error("popen failed for: " + command);
  std::array<char, 4096> buffer{};
  size_t n = 0;
  while ((n = std::fread(buffer.data(), 1, buffer.size(), pipe)) > 0) result.output.append(buffer.data(), n);
  int status = ::pclose(pipe);
  result.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return result;
}

CommandStreams run_command_streams(const std::string& command) {
  const auto dir = make_temp_dir("streams");
  const auto err = dir / "stderr.txt";
  // The group's own 2> binds the command's stderr before run_command's 2>&1 applies to the group.
  const CommandResult r = run_command("{ " + command + " 2>" + shell_quote(err.string()) + "; }");
  CommandStreams s;
  s.exit_code = r.exit_code;
  s.out = r.output;
  s.err = read_text(err);
  std::filesystem::remove_all(dir);
  return s;
}

std::string read_text(const std::filesystem::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw std::runtime_error(file.string() + ": cannot read");
  return std::string(std::istreambuf_iterator<char>(in), {});
}

std::string run_python(const std::filesystem::path& script, const std::vector<std::string>& args) {
  std::string command = shell_quote(CROSSGAIT_PYTHON) + " " + shell_quote(script.string());
  for (const auto& a : args) command += " " + shell_quote(a);
  auto result = run_command(command);
  if (result.exit_code != 0) {
    throw std::runtime_error("Python reference failed (" + command + "):\n" + result.output);
  }
  return result.output;
}

std::filesystem::path write_dataset_of_version(const std::filesystem::path& dir, int version) {
  const auto script = dir / "write_dataset_of_version.py";
  std::ofstream(script) << "import sys, h5py\n"
                           "with h5py.File(sys.argv[1], 'w') as f:\n"
                           "    f.attrs['format'] = 'crossgait-dataset'\n"
                           "    f.attrs['format_version'] = int(sys.argv[2])\n";
  const auto file = dir / ("v" + std::to_string(version) + ".h5");
  run_python(script, {file.string(), std::to_string(version)});
  return file;
}

torch::Tensor read_npy_tensor(const std::filesystem::path& file) {
  auto a = util::read_npy(file);
  if (a.descr != "<f4") throw std::runtime_error(file.string() + ": expected float32");
  auto t = torch::empty(a.shape, torch::kFloat);
  std::memcpy(t.data_ptr(), a.data.data(), a.data.size());
  return t;
}

double relative_error(const torch::Tensor& actual, const torch::Tensor& expected) {
  auto a = actual.detach().to(torch::kDouble);
  auto e = expected.detach().to(torch::kDouble);
  if (a.sizes() != e.sizes()) return std::numeric_limits<double>::infinity();
  double denom = e.norm().item<double>();
  double diff = (a - e).norm().item<double>();
  return denom > 0 ? diff / denom : diff;
}

}  // namespace crossgait::testing

namespace crossgait::testing {

const torch::Tensor& Reference::at(const std::string& key) const {
  auto it = io.find(key);
  if (it == io.end()) throw std::runtime_error("reference " + file.string() + " has no '" + key + "'");
  return it->second;
}

Reference make_reference(const std::string& what, const std::vector<std::string>& args) {
  auto dir = make_temp_dir("ref_" + what);
  Reference ref;
  ref.file = dir / (what + ".pt");
  std::vector<std::string> all = {what, ref.file.string()};
  all.insert(all.end(), args.begin(), args.end());
  run_python(source_dir() / "crossgait/models/reference_modules.py", all);
  ref.model = checkpoint::read_state_dict(ref.file, "model");
  for (auto& [name, tensor] : checkpoint::read_state_dict(ref.file, "io")) ref.io[name] = tensor;
  return ref;
}

}  // namespace crossgait::testing
