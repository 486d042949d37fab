// libFuzzer target: any bytes as a checkpoint file (a torch.save zip archive), read as the tool
// reads checkpoints: the zip check, LibTorch's archive reader, our pickle machine and storage
// loader, then the state dict under 'model' or at the top level. Bad input must end in
// CheckpointError naming the file.
#include <c10/util/Logging.h>

#include <cstddef>
#include <cstdint>
#include <string>

#include "crossgait/checkpoint/state_dict_io.h"
#include "crossgait/util/fuzz_input.h"

// LibTorch's errors (c10::Error, which our readers turn into their own) collect a symbolised
// stack trace each, milliseconds a time: nothing this target needs.
extern "C" int LLVMFuzzerInitialize(int* /*argc*/, char*** /*argv*/) {
  c10::SetStackTraceFetcher([] { return std::string(); });
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace crossgait::checkpoint;
  crossgait::util::FuzzInputFile file(data, size);
  try {
    // The entry under 'model' or the top level, by the input's length: one read an input.
    read_state_dict(file.path(), size % 2 == 0 ? "model" : "");
  } catch (const CheckpointError&) {
  }
  return 0;
}
