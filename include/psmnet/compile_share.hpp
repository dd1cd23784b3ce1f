// Sharing a first run's compiles between processes (ModelOptions::compile_share): `psmnet-cl infer` and
// its build helper compile one network from both ends into the driver's shared on-disk cache, and this is
// how each says what it compiles, so that neither compiles what the other has in hand.
#pragma once
#include <functional>
#include <string>

namespace psmnet {

// A program build, or the first launch of a kernel at one work-group size (when PoCL compiles its
// work-group function).
enum class CompileStep { Build, Launch };

struct CompileShare {
  // Before the step; `key` names it the same way in every process that runs the same network on the same
  // device. It may block (until another process has the step in the driver's cache). false for a launch
  // skips it and every later launch of that kernel at that size: the kernel does not run and what it would
  // write stays as it was (for Model::warm_kernel_cache, whose results are discarded); a build goes on
  // whatever it returns.
  std::function<bool(CompileStep step, const std::string& key)> claim;
  // After the build, or after the launch has run to completion (its work-group function is in the cache).
  std::function<void(CompileStep step, const std::string& key)> done;
};

}  // namespace psmnet
