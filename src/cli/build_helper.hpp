// A fast first run: on an empty PoCL kernel cache, `infer` compiles ~15 programs and their work-group
// functions (~1 s each on a 2-core Xeon) under PoCL's one compiler lock per process. With --build-helper,
// when the first build misses the cache, infer starts a helper: this binary again, with the hidden
// subcommand __warm-kernels, which runs psmnet::Model::warm_kernel_cache (the network last to first) so
// that the two processes compile from both ends into the shared on-disk cache. The helper is only ever an
// optimisation: its output goes to /dev/null, its failure is ignored, and it is stopped when the run ends.
#pragma once
#include <sys/types.h>

#include <CLI/CLI.hpp>
#include <functional>
#include <string>

#include "psmnet/psmnet.hpp"

namespace psmnet::cli {

struct WarmOptions {
  std::string weights, model = "auto", device;
  int height = 0, width = 0, max_disparity = 192;
  bool align_corners = false;
  long parent = 0;  // the infer process; the helper stops when it is gone
};

// The hidden subcommand (not in --help): psmnet-cl __warm-kernels --weights ... --height H --width W ...
CLI::App* add_warm_command(CLI::App& app, WarmOptions& o);
// Exit status 0 when done; anything else is only for the record (nobody waits for it).
int run_warm_command(const WarmOptions& o);

// Owns at most one helper process; the destructor stops it (SIGTERM) and reaps it.
class BuildHelper {
 public:
  BuildHelper() = default;
  BuildHelper(const BuildHelper&) = delete;
  BuildHelper& operator=(const BuildHelper&) = delete;
  ~BuildHelper();
  // Best effort: false when the process could not be started.
  bool start(const WarmOptions& o);

 private:
  pid_t pid_ = 0;
};

// The ModelOptions::on_cold_build of infer: one progress line on stderr when it is a terminal, and the
// helper for `o` (left out when o.height is 0 or `helper` is null).
std::function<void()> cold_build_hook(BuildHelper* helper, const WarmOptions& o);

}  // namespace psmnet::cli
