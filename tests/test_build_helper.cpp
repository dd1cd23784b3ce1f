// The first-run build helper of `psmnet-cl infer` (src/cli/build_helper): when the default starts it, the
// stamp that says a device's kernels were built, that a failed start changes nothing but one stderr line,
// and that the helper never outlives infer. The runs here use a PoCL cache of their own (cold).
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <catch2/catch.hpp>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>

#include "cli/build_helper.hpp"
#include "cli_util.hpp"
#include "io/array_io.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using namespace psmnet;
using cli::HelperMode;

namespace {

const std::string kData = PSMNET_TEST_DATA;
const std::string kSh = kData + "/psmnet_stackhourglass_seed1.tar";

std::string infer_args(const std::string& out, const std::string& extra) {
  return "infer --weights '" + kSh + "' --left '" + kData + "/crop_left.png' --right '" + kData +
         "/crop_right.png' --max-disparity 64 --out '" + out + "' " + extra;
}

// Empty PoCL and psmnet-cl caches in `dir` (PoCL's own folder made, as a user's would be).
std::string cold_env(const test::TempDir& dir) {
  fs::create_directories(dir / "pocl");
  return "POCL_CACHE_DIR='" + (dir / "pocl") + "' XDG_CACHE_HOME='" + dir.path.string() + "' PSMNET_TRACE_BUILDS=1";
}

std::size_t stamps(const test::TempDir& dir) {
  const fs::path p = dir.path / "psmnet-cl" / "kernels-built";
  if (!fs::exists(p)) return 0;
  return std::size_t(std::distance(fs::directory_iterator(p), fs::directory_iterator()));
}

// psmnet-cl started in the background (stderr to err_file); its pid.
pid_t spawn_cli(const std::string& args, const std::string& env, const std::string& err_file) {
  const std::string cmd = "exec env " + env + " '" + PSMNET_CLI_PATH + "' " + args + " >/dev/null 2>'" + err_file + "'";
  pid_t pid = fork();
  if (pid == 0) {
    execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  return pid;
}

// Waits up to `seconds` for `phrase` in the file; false if it never came.
bool wait_for_text(const std::string& file, const std::string& phrase, double seconds) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  while (std::chrono::steady_clock::now() < end) {
    if (test::slurp(file).find(phrase) != std::string::npos) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return false;
}

// The children of `parent` (from /proc/*/stat: the field after the command name in parentheses).
std::vector<pid_t> children_of(pid_t parent) {
  std::vector<pid_t> out;
  for (auto& e : fs::directory_iterator("/proc")) {
    const std::string name = e.path().filename().string();
    if (name.find_first_not_of("0123456789") != std::string::npos) continue;
    const std::string stat = test::slurp(e.path() / "stat");
    const std::size_t close = stat.rfind(')');
    if (close == std::string::npos) continue;
    std::istringstream rest(stat.substr(close + 1));
    std::string state;
    long ppid = 0;
    rest >> state >> ppid;
    if (ppid == parent) out.push_back(pid_t(std::stol(name)));
  }
  return out;
}

// waitpid with a deadline; false when `pid` was still running at the end.
bool wait_exit(pid_t pid, int& status, double seconds) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  while (std::chrono::steady_clock::now() < end) {
    if (waitpid(pid, &status, WNOHANG) == pid) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return false;
}

}  // namespace

TEST_CASE("build helper: the default starts it only on a first run with an idle second CPU", "[build_helper]") {
  // (mode, built before, usable CPUs, online CPUs, threads ready to run host-wide incl. the compiling one)
  CHECK(cli::choose_helper(HelperMode::Auto, false, 2, 2, 1).start);
  CHECK(cli::choose_helper(HelperMode::Auto, false, 16, 16, 15).start);
  CHECK(cli::choose_helper(HelperMode::Auto, false, -1, -1, -1).start);  // nothing known: try
  CHECK_FALSE(cli::choose_helper(HelperMode::Auto, true, 2, 2, 1).start);  // warm: a stamp
  CHECK_FALSE(cli::choose_helper(HelperMode::Auto, false, 1, 2, 1).start);  // one CPU is ours
  CHECK_FALSE(cli::choose_helper(HelperMode::Auto, false, 2, 2, 2).start);  // the other CPU is busy
  CHECK_FALSE(cli::choose_helper(HelperMode::Auto, false, 2, 2, 9).start);
  CHECK(cli::choose_helper(HelperMode::Auto, false, 2, 2, 2).why.find("no idle CPU (2 threads ready on 2 CPUs)") !=
        std::string::npos);
  // --build-helper: whenever a build misses the cache; --no-build-helper: never.
  CHECK(cli::choose_helper(HelperMode::On, true, 1, 2, 9).start);
  CHECK_FALSE(cli::choose_helper(HelperMode::Off, false, 2, 2, 1).start);
}

TEST_CASE("build helper: a cold run writes the stamp, and with it a later cold build starts no helper", "[build_helper]") {
  test::TempDir dir;
  const std::string env = cold_env(dir);
  test::CliResult r = test::run_cli(infer_args(dir / "a.pfm", ""), env);
  INFO(r.err);
  REQUIRE(r.code == 0);
  test::check_sample_disparity(dir / "a.pfm");
  // The default's choice was made (an idle CPU or not, the host decides) and was not "built before".
  CHECK(r.err.find("[trace] build helper: ") != std::string::npos);
  CHECK(r.err.find("built its kernels before") == std::string::npos);
  CHECK(stamps(dir) == 1);

  // PoCL's cache emptied in place (its folder kept, so the stamp still names it): builds miss again, but the
  // stamp says this device's kernels were built, so no helper; the run is stopped once that is said.
  for (auto& e : fs::directory_iterator(dir / "pocl")) fs::remove_all(e.path());
  const pid_t pid = spawn_cli(infer_args(dir / "b.pfm", ""), env, dir / "b.err");
  const bool said = wait_for_text(dir / "b.err", "[trace] build helper: not started: a run on this device built its kernels before", 120);
  kill(pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  INFO(test::slurp(dir / "b.err"));
  CHECK(said);

  // The two flags exclude each other.
  test::expect_cli_error(infer_args(dir / "c.pfm", "--build-helper --no-build-helper"), 2, "excludes", dir / "c.pfm");
}

TEST_CASE("build helper: when it cannot start, infer says so once and gives the reference", "[build_helper]") {
  test::TempDir dir;
  test::CliResult r =
      test::run_cli(infer_args(dir / "d.pfm", "--build-helper"), cold_env(dir) + " PSMNET_INJECT_HELPER_FAILURE=1");
  INFO(r.err);
  REQUIRE(r.code == 0);
  std::size_t n = 0;
  for (std::size_t at = 0; (at = r.err.find("could not start the build helper", at)) != std::string::npos; ++at) ++n;
  CHECK(n == 1);
  CHECK(r.err.find("psmnet-cl: could not start the build helper (No such file or directory); compiling in this process only\n") !=
        std::string::npos);
  test::check_sample_disparity(dir / "d.pfm");
}

TEST_CASE("build helper: the helper dies with infer, also when infer is killed", "[build_helper]") {
  // As the subreaper, this process inherits the helper once infer is gone, so it can wait for it.
  REQUIRE(prctl(PR_SET_CHILD_SUBREAPER, 1) == 0);
  test::TempDir dir;
  const pid_t infer = spawn_cli(infer_args(dir / "e.pfm", "--build-helper"), cold_env(dir), dir / "e.err");
  const bool started = wait_for_text(dir / "e.err", "[trace] build helper: started", 120);
  INFO(test::slurp(dir / "e.err"));
  std::this_thread::sleep_for(std::chrono::seconds(1));  // the helper has loaded and set its death signal
  std::vector<pid_t> helpers = children_of(infer);
  kill(infer, SIGKILL);
  int status = 0;
  waitpid(infer, &status, 0);
  REQUIRE(started);
  REQUIRE(helpers.size() == 1);
  // The helper gets SIGTERM when its parent dies (PR_SET_PDEATHSIG) and ends at once, mid-compile (had it
  // not set that yet, it finds its parent gone and exits 1).
  const bool ended = wait_exit(helpers[0], status, 30);
  if (!ended) kill(helpers[0], SIGKILL), waitpid(helpers[0], &status, 0);
  prctl(PR_SET_CHILD_SUBREAPER, 0);
  REQUIRE(ended);
  CHECK(((WIFSIGNALED(status) && WTERMSIG(status) == SIGTERM) || (WIFEXITED(status) && WEXITSTATUS(status) == 1)));
}

TEST_CASE("build helper: the claim table gives each compile to the first party, across processes", "[build_helper]") {
  cli::ClaimTable infer = cli::ClaimTable::create();
  REQUIRE(infer);
  using P = cli::ClaimTable::Party;
  using C = cli::ClaimTable::Claim;
  CHECK(infer.claim("a", P::Infer) == C::Mine);
  CHECK(infer.claim("a", P::Infer) == C::Mine);  // asking again changes nothing
  // The helper is another process that inherits the descriptor: it sees infer's claims, and infer its.
  int pipe_fd[2];
  REQUIRE(pipe(pipe_fd) == 0);
  const pid_t child = fork();
  if (child == 0) {
    cli::ClaimTable helper = cli::ClaimTable::attach(dup(infer.fd()));
    char r[4] = {char('0' + int(helper.claim("a", P::Helper))), char('0' + int(helper.claim("b", P::Helper))), 0, 0};
    helper.done("b");
    r[2] = char('0' + int(helper.claim("b", P::Helper)));
    (void)!write(pipe_fd[1], r, 3);
    _exit(0);
  }
  char got[4] = {0, 0, 0, 0};
  REQUIRE(read(pipe_fd[0], got, 3) == 3);
  int status = 0;
  waitpid(child, &status, 0);
  close(pipe_fd[0]), close(pipe_fd[1]);
  CHECK(got[0] == '0' + int(C::TheirsPending));  // the helper sees infer's "a", not done
  CHECK(got[1] == '0' + int(C::Mine));           // and takes "b"
  CHECK(got[2] == '0' + int(C::Mine));           // still its own once done
  CHECK(infer.claim("b", P::Infer) == C::TheirsDone);
  infer.done("a");
  // Not a table: every claim is the caller's, so no one waits.
  CHECK_FALSE(cli::ClaimTable::attach(-1));
  CHECK_FALSE(cli::ClaimTable::attach(0));
  cli::ClaimTable none;
  CHECK(none.claim("a", P::Helper) == C::Mine);
}

TEST_CASE("build helper: the helper skips what infer reached, each waits for the other's compile in hand", "[build_helper]") {
  cli::ClaimTable table = cli::ClaimTable::create();
  REQUIRE(table);
  cli::ClaimTable same = cli::ClaimTable::attach(dup(table.fd()));  // as the helper's view
  REQUIRE(same);
  using P = cli::ClaimTable::Party;
  bool infer_running = true, helper_running = true;
  CompileShare infer = cli::share_through(table, P::Infer, [&] { return helper_running; });
  CompileShare helper = cli::share_through(same, P::Helper, [&] { return infer_running; });

  // Infer claims a launch: the helper skips it, pending or done.
  CHECK(infer.claim(CompileStep::Launch, "k1"));
  CHECK_FALSE(helper.claim(CompileStep::Launch, "k1"));
  infer.done(CompileStep::Launch, "k1");
  CHECK_FALSE(helper.claim(CompileStep::Launch, "k1"));
  // A build infer has in hand: the helper waits until it is done, then builds (from the cache).
  CHECK(infer.claim(CompileStep::Build, "p1"));
  auto t0 = std::chrono::steady_clock::now();
  std::thread finisher([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    infer.done(CompileStep::Build, "p1");
  });
  CHECK(helper.claim(CompileStep::Build, "p1"));
  const double waited = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  finisher.join();
  CHECK(waited >= 0.19);
  // What the helper has in hand, infer waits for, launch or build, and then runs itself (from the cache).
  CHECK(helper.claim(CompileStep::Launch, "k2"));
  t0 = std::chrono::steady_clock::now();
  std::thread helper_done([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    helper.done(CompileStep::Launch, "k2");
  });
  CHECK(infer.claim(CompileStep::Launch, "k2"));
  CHECK(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() >= 0.19);
  helper_done.join();
  // A helper that is gone is not waited for.
  CHECK(helper.claim(CompileStep::Build, "p2"));
  helper_running = false;
  t0 = std::chrono::steady_clock::now();
  CHECK(infer.claim(CompileStep::Build, "p2"));
  CHECK(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() < 0.1);
}
