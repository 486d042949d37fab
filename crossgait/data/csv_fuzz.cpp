// libFuzzer target: any bytes as a CSV log (a time column and two named columns). Bad input
// must end in RecordingError naming the file.
#include <cstddef>
#include <cstdint>

#include "crossgait/data/csv_recording.h"
#include "crossgait/util/fuzz_input.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  crossgait::util::FuzzInputFile file(data, size);
  crossgait::data::CsvStream stream;
  stream.file = file.path();
  stream.time = "t";
  stream.columns = {"a", "b"};
  try {
    crossgait::data::read_csv_stream(stream, [](double, const std::vector<double>&) {});
  } catch (const crossgait::data::RecordingError&) {
  }
  return 0;
}
