// libFuzzer target: any bytes as a recording manifest (YAML). Bad input must end in
// RecordingError naming the manifest.
#include <cstddef>
#include <cstdint>

#include "crossgait/data/manifest.h"
#include "crossgait/util/fuzz_input.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  crossgait::util::FuzzInputFile file(data, size);
  try {
    crossgait::data::load_manifest(file.path());
  } catch (const crossgait::data::RecordingError&) {
  }
  return 0;
}
