// psmnet-cl selftest: every kernel program (kernels/*.cl but the two shared snippets), in the variants
// PSMNet runs, on small built-in inputs, and one tiny chain of them from preprocess to regression (tensors
// staying on the device), against the host references in selftest/references.hpp. What a
// user runs first on a new OpenCL driver, or when a result looks wrong (a corrupted kernel cache).
#pragma once
#include <functional>
#include <string>
#include <vector>

namespace psmnet::selftest {

struct CheckResult {
  std::string name;        // "conv2d.cl conv2d 3x3 stride 2", the kernel file first
  bool pass = false;
  double max_error = 0;    // max |device - reference| (when it ran)
  double tolerance = 0;    // the bound max_error had to meet
  std::string problem;     // why it failed: an exception's first line or "max error ... at element ..."
};

struct DeviceReport {
  std::string device;     // "0: Portable Computing Language / cpu-..."
  std::string problem;    // the device could not be opened ("" when it could)
  std::vector<CheckResult> checks;
  double build_seconds = 0;  // OpenCL program builds (most of a first run's time: PoCL compiles, then caches)
  bool pass() const;
};

// selector: as ModelOptions::device ("" = the default device (the first GPU, else the first CPU)), or "all" for every device.
// Never throws for a failing kernel (that is a report); throws Error(Device) when no device matches.
// `progress` (may be empty) is called after each check, for printing as it goes.
std::vector<DeviceReport> run(const std::string& selector,
                              const std::function<void(const DeviceReport&, const CheckResult&)>& progress = {});

}  // namespace psmnet::selftest
