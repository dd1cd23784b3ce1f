// psmnet-cl selftest [--device SEL|all]: prints selftest::run's checks per device as they finish.
#pragma once
#include <CLI/CLI.hpp>
#include <string>

namespace psmnet::cli {

struct SelftestOptions {
  std::string device;  // "" = the default device (the first GPU, else the first CPU), "all" = every device
};

CLI::App* add_selftest_command(CLI::App& app, SelftestOptions& o);

// Returns the exit code: 0 when every check passed on every device, else 5 after one stderr line naming
// the failing kernels. A selector that names no device throws Error(Device).
int run_selftest_command(const SelftestOptions& o);

}  // namespace psmnet::cli
