#include "cli/build_helper.hpp"

#include <fcntl.h>
#include <sched.h>
#include <signal.h>
#include <spawn.h>
#include <sys/prctl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <thread>
#include <vector>

#include "cl/program_cache.hpp"
#include "cl/runtime.hpp"
#include "io/files.hpp"

namespace psmnet::cli {

CLI::App* add_warm_command(CLI::App& app, WarmOptions& o) {
  auto* c = app.add_subcommand("__warm-kernels", "");
  c->group("");  // internal: started by infer, not listed in --help
  c->add_option("--weights", o.weights)->required();
  c->add_option("--model", o.model);
  c->add_option("--device", o.device);
  c->add_option("--height", o.height)->required();
  c->add_option("--width", o.width)->required();
  c->add_option("--max-disparity", o.max_disparity);
  c->add_flag("--align-corners", o.align_corners);
  c->add_option("--parent", o.parent);
  c->add_option("--precision", o.precision);
  c->add_option("--claims-fd", o.claims_fd);
  return c;
}

int run_warm_command(const WarmOptions& o) {
  // Stop with the infer process that started us, also when it is killed (checked after the prctl, in
  // case it ended before).
  if (o.parent > 0) {
    prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (getppid() != pid_t(o.parent)) return 1;
  }
  ModelOptions mo;
  mo.device = o.device;
  mo.architecture = parse_architecture(o.model);
  mo.precision = parse_precision(o.precision);
  InferOptions io;
  io.max_disparity = o.max_disparity;
  io.align_corners = o.align_corners;
  ClaimTable claims = ClaimTable::attach(o.claims_fd);
  const pid_t parent = pid_t(o.parent);
  if (claims)
    mo.compile_share = share_through(claims, ClaimTable::Party::Helper,
                                     [parent] { return parent <= 0 || getppid() == parent; });
  Model::warm_kernel_cache(o.weights, mo, o.height, o.width, io);
  return 0;
}

CompileShare share_through(ClaimTable& table, ClaimTable::Party me, std::function<bool()> other_running) {
  CompileShare share;
  share.claim = [&table, me, other_running = std::move(other_running)](CompileStep step, const std::string& key) {
    ClaimTable::Claim c = table.claim(key, me);
    // The helper launches only what it claimed: infer, past that launch, has everything before it too.
    if (me == ClaimTable::Party::Helper && step == CompileStep::Launch) return c == ClaimTable::Claim::Mine;
    // The other compiles it now: wait for it (one compile takes seconds at most; a minute is a hang).
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (c == ClaimTable::Claim::TheirsPending && other_running() && std::chrono::steady_clock::now() < end) {
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
      c = table.claim(key, me);
    }
    return true;
  };
  share.done = [&table](CompileStep, const std::string& key) { table.done(key); };
  return share;
}

BuildHelper::~BuildHelper() {
  if (pid_ <= 0) return;
  kill(pid_, SIGTERM);
  int status = 0;
  while (waitpid(pid_, &status, 0) < 0 && errno == EINTR) {
  }
}

bool BuildHelper::running() {
  if (pid_ <= 0) return false;
  int status = 0;
  if (waitpid(pid_, &status, WNOHANG) == pid_) pid_ = 0;
  return pid_ > 0;
}

std::string BuildHelper::start(const WarmOptions& o, int claims_fd) {
  if (pid_ > 0) return "";
  // Tests: a program that does not exist, so that the spawn itself fails.
  const char* exe = std::getenv("PSMNET_INJECT_HELPER_FAILURE") ? "/nonexistent/psmnet-cl" : "/proc/self/exe";
  std::vector<std::string> args{exe, "__warm-kernels", "--weights", o.weights, "--model", o.model,
                                "--height", std::to_string(o.height), "--width", std::to_string(o.width),
                                "--max-disparity", std::to_string(o.max_disparity), "--parent",
                                std::to_string(getpid())};
  if (!o.device.empty()) args.insert(args.end(), {"--device", o.device});
  if (o.align_corners) args.push_back("--align-corners");
  if (o.precision != "fp32") args.insert(args.end(), {"--precision", o.precision});
  if (claims_fd >= 0) args.insert(args.end(), {"--claims-fd", "3"});
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  if (int err = posix_spawn_file_actions_init(&fa); err != 0) return std::strerror(err);
  for (int fd : {0, 1, 2}) posix_spawn_file_actions_addopen(&fa, fd, "/dev/null", fd == 0 ? O_RDONLY : O_WRONLY, 0);
  if (claims_fd >= 0) posix_spawn_file_actions_adddup2(&fa, claims_fd, 3);  // dup2 clears close-on-exec
  pid_t pid = 0;
  const int err = posix_spawn(&pid, exe, &fa, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  if (err != 0) return std::strerror(err);
  pid_ = pid;
  return "";
}

HelperChoice choose_helper(HelperMode mode, bool built_before, int usable_cpus, int online_cpus, int runnable) {
  if (mode == HelperMode::Off) return {false, "--no-build-helper"};
  if (mode == HelperMode::On) return {true, "--build-helper"};
  if (built_before) return {false, "a run on this device built its kernels before"};
  if (usable_cpus >= 0 && usable_cpus < 2) return {false, "one CPU"};
  if (online_cpus > 0 && runnable >= online_cpus)
    return {false, "no idle CPU (" + std::to_string(runnable) + " threads ready on " + std::to_string(online_cpus) +
                       " CPUs)"};
  return {true, "first run on this device, an idle CPU"};
}

namespace {

std::uint64_t fnv1a(const std::string& s) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s) h = (h ^ c) * 1099511628211ull;
  return h;
}

// "device:inode" of a file or folder, "" when it does not exist.
std::string identity(const std::string& path, bool with_time = false) {
  struct stat st {};
  if (path.empty() || ::stat(path.c_str(), &st) != 0) return "";
  std::string id = std::to_string(st.st_dev) + ":" + std::to_string(st.st_ino);
  if (with_time)
    id += ":" + std::to_string(st.st_size) + ":" + std::to_string(st.st_mtim.tv_sec) + "." +
          std::to_string(st.st_mtim.tv_nsec);
  return id;
}

// The on-disk kernel cache the driver or psmnet-cl keeps for this device, "" for none known.
std::string kernel_cache_dir(const ocl::DeviceInfo& d) {
  if (d.platform.find("Portable Computing Language") != std::string::npos) {  // PoCL's own rule
    if (const char* p = std::getenv("POCL_CACHE_DIR"); p && *p) return p;
    const std::string home = io::user_cache_dir();
    return home.empty() ? "" : home + "/pocl/kcache";
  }
  return ocl::ProgramCache::wanted_for(d) ? ocl::ProgramCache::default_dir() : "";
}

int usable_cpus() {
  cpu_set_t set;
  CPU_ZERO(&set);
  return sched_getaffinity(0, sizeof set, &set) == 0 ? CPU_COUNT(&set) : -1;
}

int runnable_threads() {
  std::ifstream in("/proc/stat");
  std::string key;
  long n = -1;
  while (in >> key) {
    if (key == "procs_running") {
      in >> n;
      break;
    }
    in.ignore(1 << 20, '\n');
  }
  return int(n);
}

bool tracing() { return std::getenv("PSMNET_TRACE_BUILDS") != nullptr; }

}  // namespace

std::string kernels_built_stamp(const std::string& device) {
  const std::string home = io::user_cache_dir();
  if (home.empty()) return "";
  ocl::DeviceInfo d;
  try {
    d = ocl::find_device(device);
  } catch (...) {  // no such device: the Model says so in its own words
    return "";
  }
  const std::string cache = kernel_cache_dir(d), cache_id = identity(cache);
  if (!cache.empty() && cache_id.empty()) return "";  // the cache folder is gone: nothing was built there
  const std::string exe = identity("/proc/self/exe", /*with_time=*/true);
  const std::string key = d.platform + '\n' + d.name + '\n' + d.version + '\n' + d.driver_version + '\n' + exe +
                          '\n' + cache + '\n' + cache_id;
  char name[32];
  std::snprintf(name, sizeof name, "%016llx", static_cast<unsigned long long>(fnv1a(key)));
  return home + "/psmnet-cl/kernels-built/" + name;
}

void FirstRun::prepare(ModelOptions& mo) {
  mo.on_cold_build = [] {
    if (isatty(2)) {
      std::fprintf(stderr, "psmnet-cl: compiling OpenCL kernels for this device (first run only, ~10-30 s)...\n");
      std::fflush(stderr);
    }
  };
  if (o_.height <= 0) return;
  // Decided before the Model builds anything, so that both processes start compiling at once; where the
  // driver's cache is warm after all (no stamp, as after bench or eval), the helper finds every program
  // built and ends (Model::warm_kernel_cache).
  // Threads ready to run are counted first: the stamp's device lookup starts the driver's worker threads.
  const int runnable = mode_ == HelperMode::Auto ? runnable_threads() : -1;
  const bool built_before = mode_ == HelperMode::Auto && [&] {
    const std::string stamp = kernels_built_stamp(o_.device);
    return !stamp.empty() && ::access(stamp.c_str(), F_OK) == 0;
  }();
  const HelperChoice c =
      choose_helper(mode_, built_before, usable_cpus(), int(sysconf(_SC_NPROCESSORS_ONLN)), runnable);
  if (!c.start) {
    if (tracing()) std::fprintf(stderr, "[trace] build helper: not started: %s\n", c.why.c_str());
    return;
  }
  claims_ = ClaimTable::create();
  const std::string failed = helper_.start(o_, claims_ ? claims_.fd() : -1);
  if (!failed.empty()) {
    std::fprintf(stderr, "psmnet-cl: could not start the build helper (%s); compiling in this process only\n",
                 failed.c_str());
    return;
  }
  if (tracing()) std::fprintf(stderr, "[trace] build helper: started: %s\n", c.why.c_str());
  if (claims_)
    mo.compile_share = share_through(claims_, ClaimTable::Party::Infer, [this] { return helper_.running(); });
}

void FirstRun::succeeded() {
  // Also after a run that compiled nothing (the cache was warm, as after bench or eval): the next run then
  // starts no helper that would only find everything built.
  const std::string stamp = kernels_built_stamp(o_.device);
  if (stamp.empty() || ::access(stamp.c_str(), F_OK) == 0) return;
  std::error_code ec;
  std::filesystem::create_directories(std::filesystem::path(stamp).parent_path(), ec);
  // Its existence is the record; the text is for whoever looks.
  std::ofstream(stamp) << "every kernel of a psmnet-cl infer run was built on this device\n";
}

}  // namespace psmnet::cli
