#include "cli/selftest_command.hpp"

#include <cstdio>
#include <iostream>

#include "selftest/selftest.hpp"

namespace psmnet::cli {

CLI::App* add_selftest_command(CLI::App& app, SelftestOptions& o) {
  auto* st = app.add_subcommand("selftest", "Run every kernel on built-in inputs against host references (a new driver, a suspect result)");
  st->add_option("--device", o.device, "Device index, name substring, or 'all' (default: the first GPU, else the first CPU)");
  st->footer("Example: psmnet-cl selftest --device all\n"
             "Prints PASS or, per kernel variant, what is wrong (the kernel file, the error or the max error). "
             "Exit 0 when every check passes on every device, 5 otherwise. The first run on a device compiles ~20 "
             "kernel programs (PoCL caches them: later runs take seconds).");
  return st;
}

int run_selftest_command(const SelftestOptions& o) {
  std::string current;
  auto reports = psmnet::selftest::run(o.device, [&](const psmnet::selftest::DeviceReport& d, const psmnet::selftest::CheckResult& c) {
    if (d.device != current) std::cout << "selftest on " << (current = d.device) << "\n";
    char err[96];
    std::snprintf(err, sizeof err, "max error %.3g, tolerance %.3g", c.max_error, c.tolerance);
    std::cout << (c.pass ? "  PASS  " : "  FAIL  ") << c.name << (c.pass ? " (" + std::string(err) + ")" : ": " + c.problem)
              << "\n" << std::flush;
  });
  std::string failed;
  for (const auto& d : reports) {
    if (!d.problem.empty()) {
      std::cout << "device " << d.device << ": FAIL: " << d.problem << "\n";
      failed += (failed.empty() ? "" : "; ") + d.device + ": " + d.problem;
      continue;
    }
    std::string names;
    std::size_t bad = 0;
    for (const auto& c : d.checks)
      if (!c.pass) names += (bad++ ? ", " : "") + c.name;
    if (bad) {
      std::cout << "device " << d.device << ": FAIL (" << bad << " of " << d.checks.size() << " checks)\n";
      failed += (failed.empty() ? "" : "; ") + d.device + ": " + names;
    } else {
      char builds[64];
      std::snprintf(builds, sizeof builds, ", kernel builds %.1f s", d.build_seconds);
      std::cout << "device " << d.device << ": PASS (" << d.checks.size() << " checks" << builds << ")\n";
    }
  }
  std::cout << std::flush;
  if (!failed.empty()) {
    std::cerr << "psmnet-cl: selftest failed on " << failed << "\n";
    return 5;  // the CLI's device exit code
  }
  return 0;
}

}  // namespace psmnet::cli
