// libFuzzer target: any bytes as the data.pkl of a torch.save archive, run by our pickle machine.
// Persistent ids resolve through the real storage loader, over a small archive made once that
// holds the records data/0 ... data/7 (256 bytes each), so the fuzzer reaches the storage checks
// and the tensor rebuilding, not just the opcodes. Bad input must end in PickleError.
#include <c10/util/Logging.h>
#include <caffe2/serialize/inline_container.h>

#include <cstddef>
#include <cstdint>
#include <sstream>
#include <string>
#include <string_view>

#include "crossgait/checkpoint/pickle_reader.h"

namespace {

const std::string& storage_archive() {
  static const std::string bytes = [] {
    std::string out;
    {
      caffe2::serialize::PyTorchStreamWriter writer([&out](const void* data, size_t n) -> size_t {
        out.append(static_cast<const char*>(data), n);
        return n;
      });
      std::string record(256, '\0');
      for (size_t i = 0; i < record.size(); ++i) record[i] = static_cast<char>(i * 37 + 11);
      for (int key = 0; key < 8; ++key) writer.writeRecord("data/" + std::to_string(key), record.data(), record.size());
      writer.writeEndOfFile();
    }
    return out;
  }();
  return bytes;
}

}  // namespace

// LibTorch's errors (c10::Error, which our readers turn into their own) collect a symbolised
// stack trace each, milliseconds a time: nothing this target needs.
extern "C" int LLVMFuzzerInitialize(int* /*argc*/, char*** /*argv*/) {
  c10::SetStackTraceFetcher([] { return std::string(); });
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace crossgait::checkpoint;
  std::istringstream archive(storage_archive());
  caffe2::serialize::PyTorchStreamReader reader(&archive);
  try {
    auto value = unpickle(std::string_view(reinterpret_cast<const char*>(data), size), torch_storage_loader(reader));
    (void)pickle_repr(*value);  // the renderer walks whatever the pickle built
  } catch (const PickleError&) {
  }
  return 0;
}
