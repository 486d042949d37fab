// libFuzzer target: any text as a config file. Bad input must end in ConfigError naming the
// source and line.
#include <cstddef>
#include <cstdint>
#include <string>

#include "crossgait/config/config.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    crossgait::parse_config(std::string(reinterpret_cast<const char*>(data), size), "fuzz.yaml");
  } catch (const crossgait::ConfigError&) {
  }
  return 0;
}
