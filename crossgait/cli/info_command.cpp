#include <iostream>

#include "crossgait/cli/common.h"
#include "crossgait/util/system_info.h"

namespace crossgait::cli {

void add_info_command(CLI::App& app) {
  auto* info = app.add_subcommand("info", "Version, BLAS/oneDNN backend, threads and CPU features");
  info->callback([] { std::cout << util::system_report(); });
}

}  // namespace crossgait::cli
