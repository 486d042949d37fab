#include "crossgait/util/npy.h"

#include <gtest/gtest.h>

#include <cstring>
#include <fstream>

#include "crossgait/testing/test_support.h"

namespace crossgait::util {
namespace {

TEST(Npy, NumpyReadsWhatWeWriteAndWeReadItBack) {
  auto dir = testing::make_temp_dir("npy");
  std::vector<float> values(3 * 5);
  for (size_t i = 0; i < values.size(); ++i) values[i] = 0.5f * i - 2;
  NpyArray array{"<f4", {3, 5}, {}};
  array.data.resize(values.size() * 4);
  std::memcpy(array.data.data(), values.data(), array.data.size());
  write_npy(dir / "a.npy", array);
  auto script = dir / "check.py";
  std::ofstream(script) << "import sys, numpy as np\n"
                           "a = np.load(sys.argv[1])\n"
                           "assert a.dtype == np.float32 and a.shape == (3, 5), (a.dtype, a.shape)\n"
                           "assert np.array_equal(a.ravel(), np.arange(15) * 0.5 - 2)\n"
                           "np.save(sys.argv[2], np.arange(6, dtype=np.int64).reshape(2, 3))\n";
  testing::run_python(script, {(dir / "a.npy").string(), (dir / "b.npy").string()});
  auto back = read_npy(dir / "a.npy");
  EXPECT_EQ(back.shape, array.shape);
  EXPECT_EQ(back.data, array.data);
  auto b = read_npy(dir / "b.npy");
  EXPECT_EQ(b.descr, "<i8");
  EXPECT_EQ(b.shape, (std::vector<int64_t>{2, 3}));
  int64_t last = 0;
  std::memcpy(&last, b.data.data() + 5 * 8, 8);
  EXPECT_EQ(last, 5);
}

TEST(Npy, TruncatedFileIsAnError) {
  auto dir = testing::make_temp_dir("npy");
  NpyArray array{"<f8", {4}, std::vector<char>(32, 0)};
  write_npy(dir / "a.npy", array);
  std::filesystem::resize_file(dir / "a.npy", std::filesystem::file_size(dir / "a.npy") - 8);
  EXPECT_THROW(read_npy(dir / "a.npy"), std::runtime_error);
}

}  // namespace
}  // namespace crossgait::util
