#include "crossgait/checkpoint/state_dict_io.h"

#include <caffe2/serialize/inline_container.h>
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <fstream>
#include <random>
#include <sstream>

#include "crossgait/checkpoint/pickle_reader.h"
#include "crossgait/testing/test_support.h"
#include "crossgait/testing/full_disk.h"

namespace crossgait::checkpoint {
namespace {

namespace fs = std::filesystem;
using crossgait::testing::make_temp_dir;
using crossgait::testing::run_python;
using crossgait::testing::source_dir;
using crossgait::testing::with_full_disk;

fs::path reference_script() {
  return source_dir() / "crossgait" / "checkpoint" / "state_dict_io_reference.py";
}

std::string read_file(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

void write_file(const fs::path& path, std::string_view bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// Python's names for dtypes, as str(t.dtype) without "torch.".
const std::vector<std::pair<std::string, c10::ScalarType>>& dtype_names() {
  static const std::vector<std::pair<std::string, c10::ScalarType>> names = {
      {"float32", torch::kFloat32}, {"float16", torch::kFloat16}, {"bfloat16", torch::kBFloat16},
      {"float64", torch::kFloat64}, {"int64", torch::kInt64},     {"int32", torch::kInt32},
      {"int16", torch::kInt16},     {"int8", torch::kInt8},       {"uint8", torch::kUInt8},
      {"bool", torch::kBool},
  };
  return names;
}

c10::ScalarType parse_dtype(const std::string& name) {
  for (const auto& [n, t] : dtype_names()) {
    if (n == name) return t;
  }
  throw std::runtime_error("unknown dtype " + name);
}

std::string dtype_name(c10::ScalarType type) {
  for (const auto& [n, t] : dtype_names()) {
    if (t == type) return n;
  }
  throw std::runtime_error("no name for dtype");
}

std::string raw_bytes(const torch::Tensor& t) {
  auto c = t.contiguous();
  return std::string(static_cast<const char*>(c.data_ptr()), c.nbytes());
}

bool bit_equal(const torch::Tensor& a, const torch::Tensor& b) {
  return a.scalar_type() == b.scalar_type() && a.sizes() == b.sizes() &&
         raw_bytes(a) == raw_bytes(b);
}

std::vector<std::string> split(const std::string& s, char sep) {
  std::vector<std::string> parts;
  std::string part;
  std::istringstream in(s);
  while (std::getline(in, part, sep)) parts.push_back(part);
  if (!s.empty() && s.back() == sep) parts.emplace_back();
  return parts;
}

std::vector<int64_t> parse_shape(const std::string& s) {
  std::vector<int64_t> shape;
  for (const auto& p : split(s, ',')) {
    if (!p.empty()) shape.push_back(std::stoll(p));
  }
  return shape;
}

// The independent truth: tensors rebuilt from raw bytes listed in a manifest.
StateDict read_truth(const fs::path& manifest) {
  StateDict out;
  std::ifstream in(manifest);
  std::string line;
  while (std::getline(in, line)) {
    auto f = split(line, '\t');
    if (f.size() != 4) throw std::runtime_error("bad manifest line: " + line);
    auto t = torch::empty(parse_shape(f[2]), torch::TensorOptions().dtype(parse_dtype(f[1])));
    std::string bytes = read_file(f[3]);
    if (bytes.size() != t.nbytes()) throw std::runtime_error("bad raw size for " + f[0]);
    if (!bytes.empty()) std::memcpy(t.data_ptr(), bytes.data(), bytes.size());
    out.emplace_back(f[0], t);
  }
  return out;
}

void write_truth(const fs::path& dir, const StateDict& sd) {
  std::ofstream manifest(dir / "manifest.tsv");
  for (size_t i = 0; i < sd.size(); ++i) {
    auto raw = dir / ("raw_" + std::to_string(i) + ".bin");
    write_file(raw, raw_bytes(sd[i].second));
    std::string shape;
    for (size_t d = 0; d < sd[i].second.sizes().size(); ++d) {
      shape += (d ? "," : "") + std::to_string(sd[i].second.size(d));
    }
    manifest << sd[i].first << '\t' << dtype_name(sd[i].second.scalar_type()) << '\t' << shape
             << '\t' << raw.string() << '\n';
  }
}

const torch::Tensor& get(const StateDict& sd, const std::string& name) {
  for (const auto& [n, t] : sd) {
    if (n == name) return t;
  }
  throw std::runtime_error("no tensor " + name);
}

void expect_same(const StateDict& actual, const StateDict& expected) {
  ASSERT_EQ(actual.size(), expected.size());
  for (size_t i = 0; i < actual.size(); ++i) {
    EXPECT_EQ(actual[i].first, expected[i].first);
    EXPECT_TRUE(bit_equal(actual[i].second, expected[i].second))
        << actual[i].first << ": " << actual[i].second << " vs " << expected[i].second;
  }
}

// Runs `fn`, which must throw CheckpointError; returns its message.
template <class F>
std::string checkpoint_error(F&& fn) {
  try {
    fn();
  } catch (const CheckpointError& e) {
    return e.what();
  }
  ADD_FAILURE() << "no CheckpointError";
  return "";
}

template <class F>
std::string pickle_error(F&& fn) {
  try {
    fn();
  } catch (const PickleError& e) {
    return e.what();
  }
  ADD_FAILURE() << "no PickleError";
  return "";
}

// Files written once by the Python reference for the whole suite.
class StateDictIoTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new fs::path(make_temp_dir("state_dict_io"));
    run_python(reference_script(), {"make", dir_->string()});
  }
  static void TearDownTestSuite() {
    fs::remove_all(*dir_);
    delete dir_;
  }
  static fs::path file(const std::string& name) { return *dir_ / name; }
  static fs::path* dir_;
};
fs::path* StateDictIoTest::dir_ = nullptr;

TEST_F(StateDictIoTest, ReadsPythonCheckpointBitExactly) {
  const StateDict truth = read_truth(file("truth.tsv"));
  for (const char* name : {"model.pt", "model_p4.pt", "model_p5.pt"}) {
    SCOPED_TRACE(name);
    StateDict sd = read_state_dict(file(name));
    expect_same(sd, truth);
    // Views keep sharing their storage, with their own strides and offsets, as in Python.
    const auto& w = get(sd, "fc.weight");
    const auto& t = get(sd, "shared.t");
    EXPECT_TRUE(t.is_alias_of(w));
    EXPECT_TRUE(get(sd, "shared.t_again").is_alias_of(w));
    EXPECT_TRUE(get(sd, "shared.row").is_alias_of(w));
    EXPECT_EQ(t.strides(), torch::IntArrayRef({1, 4}));
    EXPECT_EQ(get(sd, "shared.row").storage_offset(), 4);
    EXPECT_EQ(get(sd, "expanded").stride(1), 0);
    EXPECT_FALSE(get(sd, "noncontig").is_contiguous());
  }
}

// The lazy reader against the same truth: names, dtypes and shapes before any tensor is read,
// then each tensor read alone, bit-exact, with its strides and offset.
TEST_F(StateDictIoTest, LazyStateDictReadsEachTensorAloneBitExactly) {
  const StateDict truth = read_truth(file("truth.tsv"));
  for (const char* name : {"model.pt", "model_p4.pt", "model_p5.pt"}) {
    SCOPED_TRACE(name);
    const LazyStateDict lazy(file(name));
    ASSERT_EQ(lazy.entries().size(), truth.size());
    for (size_t i = 0; i < truth.size(); ++i) {
      const auto& [key, meta] = lazy.entries()[i];
      EXPECT_EQ(key, truth[i].first);
      EXPECT_TRUE(meta.is_meta()) << key;
      EXPECT_EQ(meta.sizes(), truth[i].second.sizes()) << key;
      EXPECT_EQ(meta.scalar_type(), truth[i].second.scalar_type()) << key;
    }
    // In reverse order, so that no read can lean on an earlier one.
    for (size_t i = truth.size(); i-- > 0;) {
      const auto t = lazy.load(truth[i].first);
      EXPECT_TRUE(t.device().is_cpu());
      EXPECT_TRUE(bit_equal(t, truth[i].second)) << truth[i].first;
    }
    const auto t = lazy.load("shared.t");
    EXPECT_EQ(t.strides(), torch::IntArrayRef({1, 4}));
    EXPECT_EQ(lazy.load("shared.row").storage_offset(), 4);
    EXPECT_EQ(lazy.load("expanded").stride(1), 0);
    EXPECT_EQ(lazy.find("no.such"), nullptr);
    const auto message = checkpoint_error([&] { lazy.load("no.such"); });
    EXPECT_NE(message.find(name), std::string::npos) << message;
    EXPECT_NE(message.find("no.such"), std::string::npos) << message;
  }
}

// A record shorter than its storage is found when that tensor is read, naming the file and record.
TEST_F(StateDictIoTest, LazyStateDictRefusesAShortRecordWhenItIsRead) {
  const LazyStateDict lazy(file("short_record.pt"));
  std::string message;
  for (const auto& [key, meta] : lazy.entries()) {
    try {
      lazy.load(key);
    } catch (const CheckpointError& e) {
      message = e.what();
    }
  }
  EXPECT_NE(message.find("short_record.pt"), std::string::npos) << message;
  EXPECT_NE(message.find("data/0"), std::string::npos) << message;
  EXPECT_NE(checkpoint_error([&] { LazyStateDict missing(file("missing_record.pt")); }).find("data/0"),
            std::string::npos);
}

TEST_F(StateDictIoTest, KeepsTheExtrasNextToTheModel) {
  EXPECT_EQ(read_checkpoint_keys(file("model.pt")),
            (std::vector<std::string>{"model", "epoch", "args", "np_scalar", "optimizer"}));
  auto root = read_checkpoint(file("model.pt"));
  const auto& top = root->as<PickleDict>();
  EXPECT_EQ(top.class_name, "");  // a plain dict
  EXPECT_EQ(top.find("model")->as<PickleDict>().class_name, "collections.OrderedDict");
  EXPECT_EQ(top.find("epoch")->as<int64_t>(), 7);
  const auto& args = top.find("args")->as<PickleObject>();
  EXPECT_EQ(args.class_name, "argparse.Namespace");
  ASSERT_TRUE(args.state);
  EXPECT_DOUBLE_EQ(args.state->as<PickleDict>().find("lr")->as<double>(), 0.1);
  EXPECT_EQ(args.state->as<PickleDict>().find("preset")->as<std::string>(), "small");
  EXPECT_EQ(top.find("np_scalar")->as<PickleObject>().class_name, "numpy.core.multiarray.scalar");
  // Optimiser state: int keys, momentum buffers as tensors.
  const auto& state = top.find("optimizer")->as<PickleDict>().find("state")->as<PickleDict>();
  ASSERT_FALSE(state.empty());
  EXPECT_EQ(state.items()[0].first->as<int64_t>(), 0);
}

TEST_F(StateDictIoTest, ReadsABareDictOfParameters) {
  expect_same(read_state_dict(file("params.pt"), ""), read_truth(file("params.tsv")));
}

TEST_F(StateDictIoTest, WritesWhatPythonReads) {
  auto dir = make_temp_dir("state_dict_io_write");
  auto base = torch::arange(12, torch::kFloat32).reshape({3, 4});
  const StateDict sd = {
      {"w.t", base.t()},  // non-contiguous
      {"w", base},
      {"rows", base.slice(0, 1, 3)},  // a view at an offset
      {"half", torch::tensor({1.5, -2.25, 65504.0}).to(torch::kHalf)},
      {"bf16", torch::tensor({0.5, 3.0}).to(torch::kBFloat16)},
      {"f64", torch::tensor({0.1, -1e300}, torch::kFloat64)},
      {"long", torch::tensor({int64_t{-1}, int64_t{5'000'000'000}})},
      {"int", torch::tensor({-7, 70000}, torch::kInt32)},
      {"bool", torch::tensor({true, false, true})},
      {"u8", torch::tensor({0, 255}, torch::kUInt8)},
      {"scalar", torch::tensor(2.5)},
      {"empty", torch::zeros({0, 4})},
      {"big", torch::arange(70000, torch::kFloat32)},
      {"n\xc3\xa4me.with.dots", torch::ones({1, 1, 1})},
  };
  write_truth(dir, sd);
  for (std::string entry : {"model", ""}) {
    SCOPED_TRACE("entry '" + entry + "'");
    auto path = dir / "cpp.pth";
    write_state_dict(path, sd, entry);
    std::string out = run_python(reference_script(),
                                 {"check", path.string(), entry, (dir / "manifest.tsv").string()});
    EXPECT_NE(out.find("OK 14 tensors"), std::string::npos) << out;
    EXPECT_NE(out.find("archive/data.pkl"), std::string::npos) << out;
    expect_same(read_state_dict(path, entry), sd);
  }
  for (const auto& e : fs::directory_iterator(dir)) {
    EXPECT_EQ(e.path().string().find(".tmp-"), std::string::npos) << e.path();
  }
  auto message = checkpoint_error([&] { write_state_dict(dir / "no_such_dir" / "x.pth", sd); });
  EXPECT_NE(message.find("x.pth"), std::string::npos) << message;
  fs::remove_all(dir);
}

// A checkpoint or bundle written while the disk fills up: an error naming the file, the previous
// weights still there and readable, no temporary left; the same write succeeds once there is room.
TEST_F(StateDictIoTest, AFullDiskLeavesThePreviousWeights) {
  auto dir = make_temp_dir("state_dict_io_full");
  const auto path = dir / "weights.pth";
  const StateDict small = {{"w", torch::arange(4, torch::kFloat32)}};
  write_state_dict(path, small);
  const StateDict big = {{"w", torch::ones({1 << 18})}};  // 1 MiB
  const std::string error = with_full_disk(64 << 10, [&] { write_state_dict(path, big); });
  EXPECT_NE(error.find("weights.pth"), std::string::npos) << error;
  expect_same(read_state_dict(path), small);
  for (const auto& e : fs::directory_iterator(dir)) {
    EXPECT_EQ(e.path().string().find(".tmp"), std::string::npos) << e.path();
  }
  write_state_dict(path, big);
  expect_same(read_state_dict(path), big);
  fs::remove_all(dir);
}

TEST_F(StateDictIoTest, RefusesTheLegacyFormatWithAdvice) {
  auto message = checkpoint_error([&] { read_state_dict(file("legacy.pt")); });
  EXPECT_NE(message.find("legacy.pt"), std::string::npos) << message;
  EXPECT_NE(message.find("legacy"), std::string::npos) << message;
  EXPECT_NE(message.find("torch.save(torch.load("), std::string::npos) << message;
}

TEST_F(StateDictIoTest, RefusesTruncatedGarbageEmptyAndMissingFiles) {
  auto dir = make_temp_dir("state_dict_io_bad");
  std::string valid = read_file(file("model.pt"));
  write_file(dir / "truncated.pt", valid.substr(0, valid.size() / 2));
  std::mt19937 rng(42);
  std::string garbage(4096, '\0');
  for (auto& c : garbage) c = static_cast<char>(rng());
  garbage[0] = 'G';
  write_file(dir / "garbage.pt", garbage);
  write_file(dir / "empty.pt", "");
  write_file(dir / "zip_header_only.pt", valid.substr(0, 40));
  for (const char* name :
       {"truncated.pt", "garbage.pt", "empty.pt", "zip_header_only.pt", "absent.pt"}) {
    auto message = checkpoint_error([&] { read_state_dict(dir / name); });
    EXPECT_NE(message.find(name), std::string::npos) << message;
  }
  fs::remove_all(dir);
}

TEST_F(StateDictIoTest, RefusesBrokenArchiveContents) {
  auto missing = checkpoint_error([&] { read_state_dict(file("missing_record.pt")); });
  EXPECT_NE(missing.find("missing_record.pt"), std::string::npos) << missing;
  EXPECT_NE(missing.find("data/0"), std::string::npos) << missing;
  auto short_record = checkpoint_error([&] { read_state_dict(file("short_record.pt")); });
  EXPECT_NE(short_record.find("short_record.pt"), std::string::npos) << short_record;
  EXPECT_NE(short_record.find("data/0"), std::string::npos) << short_record;
  auto bad_pickle = checkpoint_error([&] { read_state_dict(file("bad_pickle.pt")); });
  EXPECT_NE(bad_pickle.find("bad_pickle.pt"), std::string::npos) << bad_pickle;
  EXPECT_NE(bad_pickle.find("truncated"), std::string::npos) << bad_pickle;
}

// A damaged record size in the zip's central directory (4 GB for data.pkl, found by
// fuzz_torch_archive as a 2.7 GB allocation inside LibTorch's reader) is refused before anything
// is allocated; the archive with its true sizes still reads.
TEST_F(StateDictIoTest, RefusesARecordSizeTheFileCannotHold) {
  auto dir = make_temp_dir("state_dict_io_huge_record");
  std::string bytes = read_file(file("model.pt"));
  // The central directory entry of .../data.pkl: signature PK\1\2, its name at byte 46.
  size_t entry = std::string::npos;
  for (size_t at = bytes.find("PK\x01\x02"); at != std::string::npos; at = bytes.find("PK\x01\x02", at + 1)) {
    const size_t name_length = static_cast<uint8_t>(bytes[at + 28]) | static_cast<uint8_t>(bytes[at + 29]) << 8;
    if (bytes.substr(at + 46, name_length).ends_with("data.pkl")) entry = at;
  }
  ASSERT_NE(entry, std::string::npos) << "model.pt has no central directory entry for data.pkl";
  for (size_t k : {24, 25, 26, 27}) bytes[entry + k] = '\xff';  // uncompressed size 0xffffffff ...
  bytes[entry + 27] = '\xf0';                                    // ... 0xf0ffffff: no ZIP64 marker
  write_file(dir / "huge_record.pt", bytes);
  auto message = checkpoint_error([&] { read_state_dict(dir / "huge_record.pt"); });
  EXPECT_NE(message.find("huge_record.pt"), std::string::npos) << message;
  EXPECT_NE(message.find("claims 4043309055 bytes"), std::string::npos) << message;
  EXPECT_NO_THROW(read_state_dict(file("model.pt")));
  fs::remove_all(dir);
}

TEST_F(StateDictIoTest, MissingEntryListsTheKeys) {
  auto message = checkpoint_error([&] { read_state_dict(file("model.pt"), "state_dict"); });
  EXPECT_NE(message.find("model.pt"), std::string::npos) << message;
  EXPECT_NE(message.find("'state_dict'"), std::string::npos) << message;
  EXPECT_NE(message.find("'model', 'epoch', 'args'"), std::string::npos) << message;

  auto bare = checkpoint_error([&] { read_state_dict(file("params.pt")); });
  EXPECT_NE(bare.find("bare state dict"), std::string::npos) << bare;
}

TEST_F(StateDictIoTest, RefusesNonTensorsWhereTensorsAreExpected) {
  auto epoch = checkpoint_error([&] { read_state_dict(file("model.pt"), "epoch"); });
  EXPECT_NE(epoch.find("model.pt"), std::string::npos) << epoch;
  EXPECT_NE(epoch.find("not a dict of tensors"), std::string::npos) << epoch;
  auto optimizer = checkpoint_error([&] { read_state_dict(file("model.pt"), "optimizer"); });
  EXPECT_NE(optimizer.find("param_groups"), std::string::npos) << optimizer;
  auto top = checkpoint_error([&] { read_state_dict(file("model.pt"), ""); });
  EXPECT_NE(top.find("'epoch'"), std::string::npos) << top;
}

struct OrderImpl : torch::nn::Module {
  OrderImpl() {
    register_buffer("scale", torch::ones({1}));
    body = register_module("body", torch::nn::Sequential(torch::nn::Linear(3, 4), torch::nn::ReLU(),
                                                         torch::nn::Linear(4, 2)));
    head = register_module("head", torch::nn::Linear(2, 1));
    gain = register_parameter("gain", torch::ones({2}));
  }
  torch::nn::Sequential body{nullptr};
  torch::nn::Linear head{nullptr};
  torch::Tensor gain;
};
TORCH_MODULE(Order);

TEST_F(StateDictIoTest, ModuleStateDictOrderMatchesPython) {
  std::vector<std::string> expected;
  std::ifstream in(file("order.txt"));
  for (std::string line; std::getline(in, line);) expected.push_back(line);
  Order order;
  std::vector<std::string> actual;
  for (const auto& [name, t] : module_state_dict(*order)) {
    std::string shape;
    for (size_t d = 0; d < t.sizes().size(); ++d)
      shape += (d ? "," : "") + std::to_string(t.size(d));
    actual.push_back(name + "\t" + shape);
  }
  EXPECT_EQ(actual, expected);
}

TEST(StateDictLoadTest, CopiesByNameAndConvertsDtypes) {
  Order order;
  StateDict file;
  for (const auto& [name, t] : module_state_dict(*order)) {
    file.emplace_back(name, torch::rand(t.sizes(), torch::kFloat64));
  }
  file[0].second = file[0].second.to(torch::kHalf);      // gain
  file[1].second = file[1].second.to(torch::kBFloat16);  // scale
  file.emplace_back("extra", torch::zeros({3}));
  auto report = load_state_dict(*order, file, "ckpt.pth");
  EXPECT_EQ(report.loaded.size(), 8u);
  EXPECT_TRUE(report.missing.empty());
  EXPECT_EQ(report.unexpected, std::vector<std::string>{"extra"});
  auto loaded = module_state_dict(*order);
  for (size_t i = 0; i < loaded.size(); ++i) {
    EXPECT_EQ(loaded[i].second.scalar_type(), torch::kFloat32);
    EXPECT_TRUE(torch::equal(loaded[i].second, file[i].second.to(torch::kFloat32)))
        << loaded[i].first;
  }
  EXPECT_TRUE(order->gain.requires_grad());
}

TEST(StateDictLoadTest, ShapeMismatchNamesTheKeyAndBothShapes) {
  Order order;
  StateDict file = module_state_dict(*order);
  auto before = order->head->weight.clone();
  for (auto& [name, t] : file) t = t.clone() + 1;
  for (auto& [name, t] : file) {
    if (name == "head.weight") t = torch::zeros({1, 3});
  }
  auto message = checkpoint_error([&] { load_state_dict(*order, file, "ckpt.pth"); });
  EXPECT_NE(message.find("ckpt.pth: 'head.weight' has shape [1, 3] in the file but [1, 2] in the "
                         "model"),
            std::string::npos)
      << message;
  // Nothing was copied: the load is all or nothing.
  EXPECT_TRUE(torch::equal(order->head->weight, before));
  EXPECT_TRUE(torch::equal(order->gain, torch::ones({2})));
}

TEST(StateDictLoadTest, MissingUnexpectedAndPrefix) {
  Order order;
  StateDict full = module_state_dict(*order);
  StateDict partial(full.begin() + 2, full.end());  // without gain and scale
  auto missing = checkpoint_error([&] { load_state_dict(*order, partial, "ckpt.pth"); });
  EXPECT_NE(missing.find("ckpt.pth"), std::string::npos) << missing;
  EXPECT_NE(missing.find("2 of the 8"), std::string::npos) << missing;
  EXPECT_NE(missing.find("'gain', 'scale'"), std::string::npos) << missing;

  LoadOptions lenient;
  lenient.allow_missing = true;
  auto report = load_state_dict(*order, partial, "ckpt.pth", lenient);
  EXPECT_EQ(report.missing, (std::vector<std::string>{"gain", "scale"}));

  StateDict prefixed;
  for (const auto& [name, t] : full) prefixed.emplace_back("encoder." + name, t.clone());
  prefixed.emplace_back("decoder.x", torch::zeros({1}));
  LoadOptions with_prefix;
  with_prefix.prefix = "encoder.";
  with_prefix.allow_unexpected = false;
  report = load_state_dict(*order, prefixed, "ckpt.pth", with_prefix);
  EXPECT_EQ(report.loaded.size(), 8u);
  EXPECT_TRUE(report.unexpected.empty());  // decoder.* is outside the prefix

  auto none = checkpoint_error([&] { load_state_dict(*order, prefixed, "ckpt.pth"); });
  EXPECT_NE(none.find("No key matched"), std::string::npos) << none;
  EXPECT_NE(none.find("'encoder.gain'"), std::string::npos) << none;

  StateDict with_extra = full;
  for (int i = 0; i < 12; ++i) with_extra.emplace_back("x" + std::to_string(i), torch::zeros({1}));
  LoadOptions strict;
  strict.allow_unexpected = false;
  auto unexpected =
      checkpoint_error([&] { load_state_dict(*order, with_extra, "ckpt.pth", strict); });
  EXPECT_NE(unexpected.find("12 tensors in the file are not in the model"), std::string::npos)
      << unexpected;
  EXPECT_NE(unexpected.find("(and 2 more)"), std::string::npos) << unexpected;
}

// --- the pickle machine on its own ---

PickleValuePtr unpickle_file(const fs::path& path) {
  std::string bytes = read_file(path);
  return unpickle(bytes);
}

const PickleValuePtr& value_of(const PickleDict& d,
                               const std::function<bool(const PickleValue&)>& key) {
  for (const auto& [k, v] : d.items()) {
    if (key(*k)) return v;
  }
  throw std::runtime_error("key not found");
}

TEST_F(StateDictIoTest, PickleReaderReadsEveryProtocol) {
  for (int protocol = 2; protocol <= 5; ++protocol) {
    SCOPED_TRACE("protocol " + std::to_string(protocol));
    auto root = unpickle_file(file("misc_p" + std::to_string(protocol) + ".pkl"));
    const auto& d = root->as<PickleDict>();
    EXPECT_EQ(d.class_name, "collections.OrderedDict");
    EXPECT_EQ(d.size(), 21u);
    EXPECT_EQ(d.find("int_small")->as<int64_t>(), 5);
    EXPECT_EQ(d.find("int_neg")->as<int64_t>(), -70000);
    EXPECT_EQ(d.find("int_big")->as<int64_t>(), int64_t{1} << 40);
    EXPECT_EQ(d.find("int_huge")->as<PickleObject>().class_name, "builtins.int");
    EXPECT_DOUBLE_EQ(d.find("float")->as<double>(), 0.1);
    EXPECT_TRUE(d.find("none")->is<PickleNone>());
    EXPECT_TRUE(d.find("true")->as<bool>());
    EXPECT_FALSE(d.find("false")->as<bool>());
    EXPECT_EQ(d.find("str")->as<std::string>(), "h\xc3\xa9llo \xe2\x9c\x93");
    EXPECT_EQ(d.find("long_str")->as<std::string>(), std::string(300, 'x'));
    EXPECT_EQ(d.find("bytes")->as<PickleBytes>().data, std::string("\x00\xff\x10", 3));
    EXPECT_EQ(pickle_repr(*d.find("list")), "[1, [2, 3], ()]");
    EXPECT_EQ(pickle_repr(*d.find("tuple")), "(1, 'a', 2.5)");
    EXPECT_EQ(pickle_repr(*d.find("set")), "[3]");
    EXPECT_EQ(value_of(d, [](const PickleValue& k) { return k.is<int64_t>(); })->as<std::string>(),
              "int key");
    EXPECT_EQ(
        value_of(d, [](const PickleValue& k) { return k.is<PickleTuple>(); })->as<std::string>(),
        "tuple key");
    const auto& ns = d.find("ns")->as<PickleObject>();
    EXPECT_EQ(ns.class_name, "argparse.Namespace");
    EXPECT_EQ(ns.state->as<PickleDict>().find("a")->as<int64_t>(), 1);
    EXPECT_EQ(pickle_repr(*d.find("od")), "collections.OrderedDict({'b': 2, 'a': 1})");
    const auto& many = d.find("many")->as<PickleList>().items;
    ASSERT_EQ(many.size(), 300u);
    EXPECT_EQ(many[299]->as<std::string>(), "s299");
    EXPECT_EQ(d.find("shared").get(), d.find("shared_again").get());  // memo keeps identity
  }
}

TEST(PickleReaderTest, RejectsMalformedInput) {
  using namespace std::string_literals;
  const std::vector<std::pair<std::string, std::string>> cases = {
      {""s, "truncated"},
      {"\x80\x02"s, "truncated"},
      {"\x80\x02\xff."s, "unknown pickle opcode 0xff"},
      {"\x80\x06N."s, "unsupported pickle protocol 6"},
      {"\x80\x02."s, "stack underflow"},
      {"\x80\x02N(."s, "stack underflow"},  // MARK hides what is below it
      {"\x80\x02Ns."s, "stack underflow"},
      {"\x80\x02X\x05\x00\x00\x00"
       "ab"s,
       "truncated"},
      {"\x80\x02X\xff\xff\xff\xff."s, "truncated"},
      {"\x80\x02h\x05."s, "memo key 5"},
      {"\x80\x02K\x01K\x02K\x03s."s, "SETITEM on an int"},
      {"\x80\x02t."s, "no MARK"},
      {"\x80\x02NQ."s, "persistent id"},
      {"\x80\x02NNR."s, "not a tuple"},
      {"\x80\x02\x63torch._utils\n_rebuild_tensor_v2\n(NNNNtR."s, "not a storage"},
      {"\x80\x02S'a'\n."s, "unsupported pickle opcode"},
  };
  for (const auto& [bytes, expected] : cases) {
    auto message = pickle_error([&] { unpickle(bytes); });
    EXPECT_NE(message.find(expected), std::string::npos) << "'" << expected << "' in: " << message;
  }
}

// _rebuild_tensor_v2(storage, offset, size, stride, False, None) over a 6-element storage.
std::string rebuild_pickle(int64_t offset, const std::vector<int64_t>& size,
                           const std::vector<int64_t>& stride) {
  auto integer = [](int64_t v) {
    std::string s;
    if (v >= 0 && v < 256) return std::string("K") + static_cast<char>(v);
    if (v >= INT32_MIN && v <= INT32_MAX) {
      s = "J";
      for (int i = 0; i < 4; ++i)
        s += static_cast<char>((static_cast<uint32_t>(v) >> (8 * i)) & 0xff);
      return s;
    }
    s = "\x8a\x08";
    for (int i = 0; i < 8; ++i)
      s += static_cast<char>((static_cast<uint64_t>(v) >> (8 * i)) & 0xff);
    return s;
  };
  std::string p = "\x80\x02\x63torch._utils\n_rebuild_tensor_v2\n(NQ" + integer(offset) + "(";
  for (auto v : size) p += integer(v);
  p += "t(";
  for (auto v : stride) p += integer(v);
  return p + "t\x89NtR.";
}

TEST(PickleReaderTest, ChecksThatTensorsFitTheirStorage) {
  auto storage = torch::arange(6, torch::kFloat32);
  PersistentLoader loader = [&](const PickleValuePtr&) {
    return make_pickle_value(PickleStorage{storage, "cpu"});
  };
  auto ok = unpickle(rebuild_pickle(0, {2, 3}, {3, 1}), loader)->as<torch::Tensor>();
  EXPECT_TRUE(torch::equal(ok, storage.reshape({2, 3})));
  EXPECT_TRUE(ok.is_alias_of(storage));
  auto last = unpickle(rebuild_pickle(3, {3}, {1}), loader)->as<torch::Tensor>();
  EXPECT_EQ(last[2].item<float>(), 5.0f);
  EXPECT_EQ(unpickle(rebuild_pickle(6, {0, 3}, {3, 1}), loader)->as<torch::Tensor>().numel(), 0);

  const std::vector<std::tuple<int64_t, std::vector<int64_t>, std::vector<int64_t>, std::string>>
      bad = {
          {1, {2, 3}, {3, 1}, "does not fit"},
          {0, {7}, {1}, "does not fit"},
          {0, {2, 3}, {4, 1}, "does not fit"},
          {7, {0}, {1}, "does not fit"},
          {0, {2, 3}, {3}, "differ in length"},
          {-1, {1}, {1}, "negative storage offset"},
          {0, {2}, {-1}, "negative size or stride"},
          {0, {int64_t{1} << 62, 8}, {1, 1}, "overflows"},
          {0, {2, int64_t{1} << 62}, {0, int64_t{1} << 62}, "overflows"},
      };
  for (const auto& [offset, size, stride, expected] : bad) {
    auto message = pickle_error([&] { unpickle(rebuild_pickle(offset, size, stride), loader); });
    EXPECT_NE(message.find(expected), std::string::npos) << "'" << expected << "' in: " << message;
  }
}

// Every truncation and many single-byte corruptions either load or throw PickleError.
TEST_F(StateDictIoTest, PickleReaderSurvivesTruncationAndCorruption) {
  caffe2::serialize::PyTorchStreamReader reader(file("model.pt").string());
  auto [data, size] = reader.getRecord("data.pkl");
  const std::string model_pkl(static_cast<const char*>(data.get()), size);
  auto loader = torch_storage_loader(reader);
  const std::string misc_pkl = read_file(file("misc_p4.pkl"));
  int failures = 0;
  auto attempt = [&](const std::string& bytes) {
    try {
      unpickle(bytes, loader);
    } catch (const PickleError&) {
    } catch (const std::exception& e) {
      if (++failures < 5) ADD_FAILURE() << "not a PickleError: " << e.what();
    }
  };
  for (const std::string* original : {&model_pkl, &misc_pkl}) {
    for (size_t n = 0; n < original->size(); ++n) attempt(original->substr(0, n));
    std::mt19937 rng(7);
    for (size_t pos = 0; pos < original->size(); ++pos) {
      for (int k = 0; k < 3; ++k) {
        std::string mutated = *original;
        mutated[pos] = static_cast<char>(k == 0 ? 0xff : k == 1 ? mutated[pos] ^ 1 : rng());
        attempt(mutated);
      }
    }
  }
  EXPECT_EQ(failures, 0);
}

TEST(PickleReaderTest, DeepNestingDoesNotOverflowTheStack) {
  const size_t depth = 1'000'000;
  std::string p = "\x80\x02" + std::string(depth, ']') + std::string(depth - 1, 'a') + ".";
  auto root = unpickle(p);
  size_t levels = 1;
  const PickleValue* v = root.get();
  while (!v->as<PickleList>().items.empty()) {
    v = v->as<PickleList>().items[0].get();
    ++levels;
  }
  EXPECT_EQ(levels, depth);
  root.reset();  // must not recurse a million frames deep
}

}  // namespace
}  // namespace crossgait::checkpoint
