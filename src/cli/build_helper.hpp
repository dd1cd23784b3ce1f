// A fast first run: on an empty PoCL kernel cache, `infer` compiles ~15 programs and their work-group
// functions (~1 s each) under PoCL's one compiler lock per process. On a first run infer starts a helper
// before anything is built: this binary again, with the hidden subcommand __warm-kernels, which runs
// psmnet::Model::warm_kernel_cache (the network last to first) so that the two processes compile from both
// ends into the shared on-disk cache, splitting the compiles through a ClaimTable (neither compiles what
// the other has in hand). The helper is only ever an optimisation: its output goes to /dev/null, its
// failure is ignored, and it is stopped when the run ends (and dies with infer if that is killed). By
// default it is started only where it can help: no earlier run on this device ended well (a stamp file,
// see kernels_built_stamp), at least two CPUs are ours and one of them is idle; it costs ~10% more CPU
// in all (both load the model and initialise the driver).
#pragma once
#include <sys/types.h>

#include <CLI/CLI.hpp>
#include <functional>
#include <string>

#include "cli/claim_table.hpp"
#include "psmnet/psmnet.hpp"

namespace psmnet::cli {

struct WarmOptions {
  std::string weights, model = "auto", device;
  int height = 0, width = 0, max_disparity = 192;
  bool align_corners = false;
  long parent = 0;  // the infer process; the helper stops when it is gone
  std::string precision = "fp32";  // the run's storage precision: the helper warms the same programs
  int claims_fd = -1;  // the helper: infer's ClaimTable, inherited (-1: none, compile what it reaches)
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
  // Best effort: "" when started, else why not (strerror's text). claims_fd: a ClaimTable's descriptor
  // the helper gets as its fd 3 (-1: none).
  std::string start(const WarmOptions& o, int claims_fd = -1);
  // Started and not yet ended (reaps it when it has).
  bool running();

 private:
  pid_t pid_ = 0;
};

// --build-helper (On: whenever a build misses the cache), --no-build-helper (Off), neither (Auto).
enum class HelperMode { Auto, On, Off };

struct HelperChoice {
  bool start = false;
  std::string why;  // one phrase, for PSMNET_TRACE_BUILDS
};
// The decision, made before the Model loads. built_before: a stamp says a run on this
// device already ended well, so its kernels are built (the few compiles left do not pay for a second process).
// usable_cpus: the CPUs this process may run on; online_cpus and runnable (threads ready to run on the
// whole host, this one included, /proc/stat's procs_running) tell whether one of them is idle,
// as the helper only pays with an idle core. A negative count is unknown and does not stop the helper.
HelperChoice choose_helper(HelperMode mode, bool built_before, int usable_cpus, int online_cpus, int runnable);

// The stamp file of "every kernel of a run was built" for the device `device` selects, under
// $XDG_CACHE_HOME (else ~/.cache)/psmnet-cl/kernels-built/: its name hashes the device, its driver, this
// psmnet-cl binary (a new build may bring new kernels) and the identity (device + inode) of PoCL's kernel
// cache folder, so a deleted or another POCL_CACHE_DIR counts as cold. "" when there is no cache folder
// or no such device. PoCL's cache itself is the authority; the stamp only says when not to start the helper.
std::string kernels_built_stamp(const std::string& device);

// Owns the first-run state of one single-pair infer: the helper, started before the Model loads as
// choose_helper says (none when o.height is 0), the table the two share their compiles through, the
// progress line on stderr (a terminal) at the first build that misses the cache and, once the run has
// succeeded, the stamp. Declared before the Model: the helper is stopped after the Model
// is gone.
class FirstRun {
 public:
  FirstRun(HelperMode mode, WarmOptions o) : mode_(mode), o_(std::move(o)) {}
  // Starts the helper (if any) and sets the Model's on_cold_build and, with a helper, compile_share.
  void prepare(ModelOptions& mo);
  // Call after the run's outputs are written: writes the stamp where there is none (best effort).
  void succeeded();

 private:
  HelperMode mode_;
  WarmOptions o_;
  ClaimTable claims_;
  BuildHelper helper_;
};

// The helper's side of the share (run_warm_command): it skips a launch that infer has claimed (infer,
// going first to last, is past it) and waits for a build infer has in hand; infer's side waits for
// whatever the helper has in hand. `other_running` says whether the other process is still there.
CompileShare share_through(ClaimTable& table, ClaimTable::Party me, std::function<bool()> other_running);

}  // namespace psmnet::cli
