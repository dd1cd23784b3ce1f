#include "cli/build_helper.hpp"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <vector>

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
  InferOptions io;
  io.max_disparity = o.max_disparity;
  io.align_corners = o.align_corners;
  Model::warm_kernel_cache(o.weights, mo, o.height, o.width, io);
  return 0;
}

BuildHelper::~BuildHelper() {
  if (pid_ <= 0) return;
  kill(pid_, SIGTERM);
  int status = 0;
  while (waitpid(pid_, &status, 0) < 0 && errno == EINTR) {
  }
}

bool BuildHelper::start(const WarmOptions& o) {
  if (pid_ > 0) return true;
  std::vector<std::string> args{"/proc/self/exe", "__warm-kernels", "--weights", o.weights, "--model", o.model,
                                "--height", std::to_string(o.height), "--width", std::to_string(o.width),
                                "--max-disparity", std::to_string(o.max_disparity), "--parent",
                                std::to_string(getpid())};
  if (!o.device.empty()) args.insert(args.end(), {"--device", o.device});
  if (o.align_corners) args.push_back("--align-corners");
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  if (posix_spawn_file_actions_init(&fa) != 0) return false;
  for (int fd : {0, 1, 2}) posix_spawn_file_actions_addopen(&fa, fd, "/dev/null", fd == 0 ? O_RDONLY : O_WRONLY, 0);
  pid_t pid = 0;
  const int err = posix_spawn(&pid, "/proc/self/exe", &fa, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  if (err != 0) return false;
  pid_ = pid;
  return true;
}

std::function<void()> cold_build_hook(BuildHelper* helper, const WarmOptions& o) {
  return [helper, o] {
    if (isatty(2)) {
      std::fprintf(stderr, "psmnet-cl: compiling OpenCL kernels for this device (first run only, ~10-30 s)...\n");
      std::fflush(stderr);
    }
    if (helper && o.height > 0) helper->start(o);
  };
}

}  // namespace psmnet::cli
