// A fast first run: on an empty PoCL kernel cache, `infer` compiles ~15 programs and their work-group
// functions (~1 s each on a 2-core Xeon) under PoCL's one compiler lock per process. When a build misses
// the cache, infer starts a helper: this binary again, with the hidden subcommand __warm-kernels, which
// runs psmnet::Model::warm_kernel_cache (the network last to first) so that the two processes compile from
// both ends into the shared on-disk cache. The helper is only ever an optimisation: its output goes to
// /dev/null, its failure is ignored, and it is stopped when the run ends (and dies with infer if that is
// killed). By default it is started only where it can help: no earlier run built this device's kernels
// (a stamp file, see kernels_built_stamp), at least two CPUs are ours and one of them is idle; it costs
// ~50% more CPU in all (both load the model, and some compiles are done twice).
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
  std::string precision = "fp32";  // the run's storage precision: the helper warms the same programs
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
  // Best effort: "" when started, else why not (strerror's text).
  std::string start(const WarmOptions& o);

 private:
  pid_t pid_ = 0;
};

// --build-helper (On: whenever a build misses the cache), --no-build-helper (Off), neither (Auto).
enum class HelperMode { Auto, On, Off };

struct HelperChoice {
  bool start = false;
  std::string why;  // one phrase, for PSMNET_TRACE_BUILDS
};
// The decision at the first build that missed the kernel cache. built_before: a stamp says a run on this
// device already built all its kernels (so the few compiles left do not pay for a second process).
// usable_cpus: the CPUs this process may run on; online_cpus and runnable (threads ready to run on the
// whole host, this compiling one included, /proc/stat's procs_running) tell whether one of them is idle,
// as the helper only pays with an idle core. A negative count is unknown and does not stop the helper.
HelperChoice choose_helper(HelperMode mode, bool built_before, int usable_cpus, int online_cpus, int runnable);

// The stamp file of "every kernel of a run was built" for the device `device` selects, under
// $XDG_CACHE_HOME (else ~/.cache)/psmnet-cl/kernels-built/: its name hashes the device, its driver, this
// psmnet-cl binary (a new build may bring new kernels) and the identity (device + inode) of PoCL's kernel
// cache folder, so a deleted or another POCL_CACHE_DIR counts as cold. "" when there is no cache folder
// or no such device. PoCL's cache itself is the authority; the stamp only says when not to start the helper.
std::string kernels_built_stamp(const std::string& device);

// Owns the first-run state of one single-pair infer: the ModelOptions::on_cold_build hook (a progress line
// on stderr when it is a terminal, and the helper as choose_helper says, none when o.height is 0) and, once
// the run has succeeded after compiling, the stamp. Declared before the Model: the helper is stopped after
// the Model is gone.
class FirstRun {
 public:
  FirstRun(HelperMode mode, WarmOptions o) : mode_(mode), o_(std::move(o)) {}
  std::function<void()> hook();
  // Call after the run's outputs are written: a run that compiled writes the stamp (best effort).
  void succeeded();

 private:
  HelperMode mode_;
  WarmOptions o_;
  BuildHelper helper_;
  bool compiled_ = false;
};

}  // namespace psmnet::cli
