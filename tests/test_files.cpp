// Files the user names are never harmed: the atomic writer replaces a symlink's target (not the link),
// writes devices, FIFOs and /dev/fd/N in place, removes only its own stale temporaries, and leaves none
// behind when psmnet-cl is signalled mid-write; inputs that are FIFOs or devices are refused before they
// are opened (each CLI run here goes through `timeout`, so a regression fails instead of hanging);
// calibrations without finite geometry are refused naming the key; ErrorCode names and exit codes.
#include <fcntl.h>
#include <spawn.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <catch2/catch.hpp>
#include <chrono>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <thread>

#include "cli_util.hpp"
#include "io/array_io.hpp"
#include "io/calib.hpp"
#include "io/files.hpp"
#include "io/outputs.hpp"
#include "psmnet/psmnet.hpp"

extern char** environ;

namespace fs = std::filesystem;
using namespace psmnet;
using test::slurp;
using test::TempDir;

namespace {

const std::string kData = PSMNET_TEST_DATA;
const std::string kSh = kData + "/psmnet_stackhourglass_seed1.tar";
const std::string kBasic = kData + "/psmnet_basic_seed1.tar";
const std::string kLeft = kData + "/crop_left.png";
const std::string kRight = kData + "/crop_right.png";

// Every CLI run of this file: a hang (an input opened before its type is checked) ends in exit 124.
const std::string kTimeout = "timeout -k 10 300";

void make_fifo(const std::string& p) { REQUIRE(::mkfifo(p.c_str(), 0600) == 0); }

mode_t lstat_mode(const std::string& p) {
  struct stat st {};
  REQUIRE(::lstat(p.c_str(), &st) == 0);
  return st.st_mode;
}

std::string infer_args(const std::string& weights, const std::string& left, const std::string& out,
                       const std::string& extra = "") {
  return "infer --weights '" + weights + "' --left '" + left + "' --right '" + kRight + "' --out '" + out +
         "' --max-disparity 64 " + extra;
}

test::CliResult expect_error(const std::string& args, const std::string& phrase, const std::string& out_file = "",
                             const std::string& env = "") {
  return test::expect_cli_error(args, 3, phrase, out_file, env + " " + kTimeout);
}

std::vector<std::string> names_in(const fs::path& dir) {
  std::vector<std::string> names;
  for (auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

}  // namespace

TEST_CASE("error codes: names and the CLI's exit codes, as docs/API.md tabulates them", "[files][errors]") {
  const std::vector<std::tuple<ErrorCode, std::string, int>> table = {
      {ErrorCode::InvalidArgument, "InvalidArgument", 3}, {ErrorCode::Io, "Io", 3},
      {ErrorCode::BadImage, "BadImage", 3},               {ErrorCode::BadCheckpoint, "BadCheckpoint", 4},
      {ErrorCode::Device, "Device", 5},                   {ErrorCode::OpenCL, "OpenCL", 5}};
  for (const auto& [code, name, exit] : table) {
    CHECK(std::string(to_string(code)) == name);
    CHECK(exit_code(code) == exit);
  }
  // The CLI exits with the same mapping: a bad checkpoint 4, a missing device 5, a missing image 3.
  TempDir t;
  CHECK(test::run_cli(infer_args(kLeft, kLeft, t / "d.pfm"), kTimeout).code == exit_code(ErrorCode::BadCheckpoint));
  CHECK(test::run_cli(infer_args(kSh, kLeft, t / "d.pfm", "--device no-such-device"), kTimeout).code ==
        exit_code(ErrorCode::Device));
  CHECK(test::run_cli(infer_args(kSh, t / "none.png", t / "d.pfm"), kTimeout).code == exit_code(ErrorCode::Io));
}

TEST_CASE("infer: an empty image says it is empty, naming which one", "[files][errors]") {
  Model m(kBasic);
  const cv::Mat good = cv::imread(kLeft, cv::IMREAD_COLOR), empty;
  InferOptions o;
  o.max_disparity = 64;
  CHECK_THROWS_WITH(m.infer(empty, good, o), Catch::StartsWith("left image is empty"));
  CHECK_THROWS_WITH(m.infer(good, cv::imread(kData + "/no_such.png"), o), Catch::StartsWith("right image is empty"));
  try {
    (void)m.infer(good, empty, o);
    FAIL("an empty right image must be refused");
  } catch (const Error& e) {
    CHECK(e.code() == ErrorCode::InvalidArgument);
  }
}

TEST_CASE("write_file_atomic: a symlink to a regular file stays a link and its target gets the bytes", "[files]") {
  TempDir t;
  fs::create_directories(t.path / "real");
  std::ofstream(t / "real/target.json") << "old";
  fs::create_symlink("real/target.json", t.path / "link.json");  // relative, as ln -s makes them
  io::write_file_atomic(t / "link.json", "new contents");
  CHECK(S_ISLNK(lstat_mode(t / "link.json")));
  CHECK(fs::read_symlink(t.path / "link.json") == "real/target.json");
  CHECK(slurp(t / "real/target.json") == "new contents");
  CHECK(names_in(t.path / "real") == std::vector<std::string>{"target.json"});  // the temporary was there
  CHECK(names_in(t.path) == std::vector<std::string>{"link.json", "real"});

  // A chain of links, the last one dangling: the file is created where the chain ends.
  fs::create_symlink(t / "link2", t.path / "link1");
  fs::create_symlink("real/new.json", t.path / "link2");
  io::write_file_atomic(t / "link1", "made");
  CHECK(S_ISLNK(lstat_mode(t / "link1")));
  CHECK(S_ISLNK(lstat_mode(t / "link2")));
  CHECK(slurp(t / "real/new.json") == "made");
}

TEST_CASE("write_file_atomic: devices, FIFOs and /dev/fd/N are written in place, never replaced", "[files]") {
  TempDir t;
  SECTION("a symlink to /dev/null") {
    fs::create_symlink("/dev/null", t.path / "null.json");
    io::write_file_atomic(t / "null.json", "{}\n");
    CHECK(S_ISLNK(lstat_mode(t / "null.json")));
    CHECK(S_ISCHR(lstat_mode("/dev/null")));
    CHECK(names_in(t.path) == std::vector<std::string>{"null.json"});
  }
  SECTION("a symlink to a FIFO: its reader gets the bytes") {
    make_fifo(t / "fifo");
    fs::create_symlink(t / "fifo", t.path / "out.json");
    // The reader is open (non-blocking) before the write, so the writer's open does not wait and the
    // few bytes fit the pipe: no thread needed, and a writer that replaced the FIFO would leave it empty.
    const int reader = ::open((t / "fifo").c_str(), O_RDONLY | O_NONBLOCK);
    REQUIRE(reader >= 0);
    io::write_file_atomic(t / "out.json", "through the fifo");
    char buf[64] = {};
    const ssize_t n = ::read(reader, buf, sizeof buf);
    ::close(reader);
    CHECK(std::string(buf, std::size_t(std::max<ssize_t>(n, 0))) == "through the fifo");
    CHECK(S_ISFIFO(lstat_mode(t / "fifo")));
    CHECK(S_ISLNK(lstat_mode(t / "out.json")));
    CHECK(names_in(t.path) == std::vector<std::string>{"fifo", "out.json"});
  }
  SECTION("/dev/fd/N and a symlink to it (what /dev/stdout is) write the open descriptor") {
    int p[2];
    REQUIRE(::pipe(p) == 0);
    const std::string fd_path = "/dev/fd/" + std::to_string(p[1]);
    io::write_file_atomic(fd_path, "one ");
    fs::create_symlink(fd_path, t.path / "stdout-like");
    io::write_file_atomic(t / "stdout-like", "two");
    ::close(p[1]);
    std::string got;
    char buf[64];
    for (ssize_t n; (n = ::read(p[0], buf, sizeof buf)) > 0;) got.append(buf, std::size_t(n));
    ::close(p[0]);
    CHECK(got == "one two");
    CHECK(S_ISLNK(lstat_mode(t / "stdout-like")));
    CHECK(names_in(t.path) == std::vector<std::string>{"stdout-like"});
  }
  SECTION("a folder is refused, untouched") {
    fs::create_directories(t.path / "dir.json");
    CHECK_THROWS_WITH(io::write_file_atomic(t / "dir.json", "x"), Catch::Contains("it is a folder"));
    CHECK(fs::is_directory(t.path / "dir.json"));
  }
}

TEST_CASE("write_file_atomic: a stale temporary of our pattern is removed, nothing else", "[files]") {
  TempDir t;
  CHECK(io::is_temporary_of("d.pfm.tmp-000000", "d.pfm"));
  CHECK(io::is_temporary_of("d.pfm.tmp-000063", "d.pfm"));
  CHECK_FALSE(io::is_temporary_of("d.pfm.tmp-000064", "d.pfm"));
  CHECK_FALSE(io::is_temporary_of("d.pfm.tmp-00001", "d.pfm"));
  CHECK_FALSE(io::is_temporary_of("d.pfm.tmp-aZ09xY", "d.pfm"));
  CHECK_FALSE(io::is_temporary_of("e.pfm.tmp-000001", "d.pfm"));
  CHECK_FALSE(io::is_temporary_of("d.pfm", "d.pfm"));

  for (const char* name : {"d.pfm.tmp-000001", "d.pfm.tmp-000002", "d.pfm.tmp-000063", "d.pfm.tmp-000064",
                           "d.pfm.tmp-00001", "d.pfm.tmp-Stale1", "x.pfm.tmp-000001", "d.pfm.tmp-000005"})
    std::ofstream(t / name) << "left over";
  fs::create_directories(t.path / "d.pfm.tmp-000003");  // our name, but a folder: not ours
  std::ofstream(t / "keep.txt") << "precious";
  fs::create_symlink("keep.txt", t.path / "d.pfm.tmp-000004");  // our name, but a link: not ours
  // A live writer holds the flock on its temporary: it must survive.
  const int held = ::open((t / "d.pfm.tmp-000005").c_str(), O_RDONLY);
  REQUIRE(held >= 0);
  REQUIRE(::flock(held, LOCK_EX) == 0);
  io::write_file_atomic(t / "d.pfm", "fresh");
  ::close(held);
  CHECK(slurp(t / "d.pfm") == "fresh");
  CHECK(slurp(t / "keep.txt") == "precious");
  CHECK(names_in(t.path) == std::vector<std::string>{"d.pfm", "d.pfm.tmp-000003", "d.pfm.tmp-000004",
                                                     "d.pfm.tmp-000005", "d.pfm.tmp-00001", "d.pfm.tmp-000064",
                                                     "d.pfm.tmp-Stale1", "keep.txt", "x.pfm.tmp-000001"});
}

namespace {

// psmnet-cl writing d.pfm with the hold_rename shim: returns its pid once its temporary exists, with
// the temporary's path.
pid_t start_held_write(const TempDir& t, std::string& temporary) {
  const std::string note = t / "note";
  std::vector<std::string> args = {"psmnet-cl", "infer", "--weights", kBasic, "--left", kLeft, "--right", kRight,
                                   "--out", t / "d.pfm", "--max-disparity", "64"};
  std::vector<std::string> env;
  for (char** e = environ; *e; ++e) env.emplace_back(*e);
  env.push_back(std::string("LD_PRELOAD=") + PSMNET_HOLD_RENAME_SHIM);
  env.push_back("PSMNET_TEST_HOLD_RENAME=" + note);
  std::vector<char*> argv, envp;
  for (auto& a : args) argv.push_back(a.data());
  for (auto& e : env) envp.push_back(e.data());
  argv.push_back(nullptr), envp.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, STDERR_FILENO, (t / "stderr").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
  pid_t pid = 0;
  REQUIRE(posix_spawn(&pid, PSMNET_CLI_PATH, &fa, nullptr, argv.data(), envp.data()) == 0);
  posix_spawn_file_actions_destroy(&fa);
  // Not a timing assertion: a bound so that a broken shim fails the test instead of hanging it.
  const auto give_up = std::chrono::steady_clock::now() + std::chrono::minutes(5);
  while (!fs::exists(note)) {
    int status = 0;
    if (::waitpid(pid, &status, WNOHANG) == pid) FAIL("psmnet-cl ended before its write: " << slurp(t / "stderr"));
    if (std::chrono::steady_clock::now() > give_up) {
      ::kill(pid, SIGKILL);
      FAIL("psmnet-cl never reached its write");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  temporary = slurp(note);
  fs::remove(note);
  return pid;
}

}  // namespace

TEST_CASE("cli: SIGTERM or SIGINT during a write removes the temporary and ends by that signal", "[files][cli]") {
  for (int sig : {SIGTERM, SIGINT}) {
    INFO("signal " << sig);
    TempDir t;
    std::string temporary;
    const pid_t pid = start_held_write(t, temporary);
    CHECK(io::is_temporary_of(fs::path(temporary).filename().string(), "d.pfm"));
    REQUIRE(fs::exists(temporary));  // the write is in flight
    REQUIRE(::kill(pid, sig) == 0);
    int status = 0;
    REQUIRE(::waitpid(pid, &status, 0) == pid);
    CHECK(WIFSIGNALED(status));
    CHECK((WIFSIGNALED(status) && WTERMSIG(status) == sig));
    CHECK_FALSE(fs::exists(temporary));
    CHECK(names_in(t.path) == std::vector<std::string>{"stderr"});
  }
}

TEST_CASE("cli: a temporary left by a killed run is removed by the next run writing that file", "[files][cli]") {
  TempDir t;
  std::string temporary;
  const pid_t pid = start_held_write(t, temporary);
  REQUIRE(::kill(pid, SIGKILL) == 0);  // no handler runs: the temporary stays
  int status = 0;
  REQUIRE(::waitpid(pid, &status, 0) == pid);
  REQUIRE(fs::exists(temporary));
  std::ofstream(t / "d.pfm.tmp-x") << "not ours";  // not the pattern: stays
  test::CliResult r = test::run_cli(infer_args(kBasic, kLeft, t / "d.pfm"), kTimeout);
  INFO(r.err);
  REQUIRE(r.code == 0);
  CHECK_FALSE(fs::exists(temporary));
  CHECK(names_in(t.path) == std::vector<std::string>{"d.pfm", "d.pfm.tmp-x", "stderr"});
}

TEST_CASE("cli: infer --out through a symlink to /dev/null leaves both as they were", "[files][cli]") {
  TempDir t;
  fs::create_symlink("/dev/null", t.path / "d.pfm");
  test::CliResult r = test::run_cli(infer_args(kBasic, kLeft, t / "d.pfm"), kTimeout);
  INFO(r.err);
  REQUIRE(r.code == 0);
  CHECK(S_ISLNK(lstat_mode(t / "d.pfm")));
  CHECK(fs::read_symlink(t.path / "d.pfm") == "/dev/null");
  CHECK(S_ISCHR(lstat_mode("/dev/null")));
  CHECK(names_in(t.path) == std::vector<std::string>{"d.pfm"});
}

TEST_CASE("cli: bench --json - prints the JSON alone on stdout, and through a link to /dev/stdout after the report", "[files][cli]") {
  const std::string bench = "bench --weights '" + kBasic +
                            "' --height 256 --width 256 --max-disparity 16 --repeat 1 --warmup 1 --no-layers --json ";
  test::CliResult r = test::run_cli(bench + "-", kTimeout);
  INFO(r.err);
  REQUIRE(r.code == 0);
  const auto j = nlohmann::json::parse(r.out);  // throws unless stdout is exactly one JSON document
  CHECK(j.at("network") == "basic");
  CHECK(j.at("height") == 256);
  CHECK(j.at("devices").size() == 1);
  CHECK(r.err.find("median") != std::string::npos);  // the human-readable report went to stderr

  // /dev/stdout is a link into /proc: the JSON goes to the descriptor, and every link stays a link.
  TempDir t;
  fs::create_symlink("/dev/stdout", t.path / "out.json");
  r = test::run_cli(bench + "'" + (t / "out.json") + "'", kTimeout);
  INFO(r.err);
  REQUIRE(r.code == 0);
  const std::size_t start = r.out.find("\n{\n");
  REQUIRE(start != std::string::npos);
  CHECK(nlohmann::json::parse(r.out.substr(start)).at("network") == "basic");
  CHECK(r.out.find("median") < start);  // the report first, then the JSON
  CHECK(S_ISLNK(lstat_mode(t / "out.json")));
  CHECK(S_ISLNK(lstat_mode("/dev/stdout")));
  CHECK(names_in(t.path) == std::vector<std::string>{"out.json"});
}

TEST_CASE("inputs: FIFOs, devices and oversized text files are refused before they are opened", "[files]") {
  TempDir t;
  make_fifo(t / "fifo");
  CHECK_THROWS_WITH(io::check_input_file(t / "fifo", "--list"), "--list '" + (t / "fifo") + "' is a FIFO, not a regular file");
  CHECK_THROWS_WITH(io::check_input_file("/dev/zero", "tile cache"),
                    "tile cache '/dev/zero' is a character device, not a regular file");
  CHECK_THROWS_WITH(io::check_input_file(t.path.string(), "image"), Catch::Contains("is a folder"));
  fs::create_symlink(t / "fifo", t.path / "link");  // followed: the link's target is what is read
  CHECK_THROWS_WITH(io::check_input_file(t / "link", "image"), Catch::Contains("is a FIFO"));
  {
    std::ofstream(t / "big.txt") << "x";
    fs::resize_file(t.path / "big.txt", io::kMaxTextInputBytes + 1);  // sparse
  }
  CHECK_THROWS_WITH(io::check_input_file(t / "big.txt", "--list", io::kMaxTextInputBytes),
                    Catch::Contains("is 16777217 bytes, more than the 16 MiB a --list may be"));
  fs::resize_file(t.path / "big.txt", io::kMaxTextInputBytes);
  CHECK_NOTHROW(io::check_input_file(t / "big.txt", "--list", io::kMaxTextInputBytes));
  CHECK_NOTHROW(io::check_input_file(t / "missing", "--list"));  // the caller's open names it
  CHECK_THROWS_WITH(io::read_npy(t / "fifo"), Catch::Contains("is a FIFO"));
  CHECK_THROWS_WITH(io::read_middlebury_calib_file(t / "fifo"), Catch::Contains("calibration '"));
}

TEST_CASE("cli: a FIFO with no writer or /dev/zero as an input is one line, exit 3, no hang", "[files][cli]") {
  TempDir t;
  make_fifo(t / "fifo");
  const std::string fifo = t / "fifo", out = t / "d.pfm";
  expect_error(infer_args(fifo, kLeft, out), "checkpoint " + fifo + ": is not a regular file (a FIFO)", out);
  expect_error(infer_args(kBasic, fifo, out), "image '" + fifo + "' is a FIFO", out);
  expect_error(infer_args(kBasic, kLeft, out, "--depth '" + (t / "z.pfm") + "' --calib '" + fifo + "'"),
               "calibration '" + fifo + "' is a FIFO", out);
  expect_error(infer_args(kBasic, kLeft, out), "tile cache '" + fifo + "' is a FIFO", out, "PSMNET_TILE_CACHE='" + fifo + "'");
  expect_error(infer_args(kBasic, kLeft, out), "tile cache '/dev/zero' is a character device", out,
               "PSMNET_TILE_CACHE=/dev/zero");
  const std::string batch = "infer --weights '" + kBasic + "' --out-dir '" + (t / "outs") + "' --list ";
  expect_error(batch + "'" + fifo + "'", "--list '" + fifo + "' is a FIFO");
  expect_error(batch + "/dev/zero", "--list '/dev/zero' is a character device");
  {
    std::ofstream(t / "big.txt") << kLeft << " " << kRight << "\n";
    fs::resize_file(t.path / "big.txt", io::kMaxTextInputBytes + 1);
  }
  expect_error(batch + "'" + (t / "big.txt") + "'", "more than the 16 MiB a --list may be");
  CHECK_FALSE(fs::exists(t.path / "outs"));
}

TEST_CASE("calibration: values with no finite geometry for the image are refused naming the key", "[files][outputs]") {
  // Middlebury's Motorcycle calibration (metres), the 300x250 crop, D = 64: finite everywhere.
  io::StereoCalibration good;
  good.focal = 3979.911, good.cx = 1244.772 - 1000, good.cy = 1019.507 - 800, good.baseline = 0.193001;
  good.doffs = 124.343;
  CHECK_FALSE(io::geometry_problem(good, 300, 250, 64).has_value());
  auto key = [&](auto change) {
    io::StereoCalibration c = good;
    change(c);
    auto p = io::geometry_problem(c, 300, 250, 64);
    return p ? p->key : std::string("none");
  };
  CHECK(key([](auto& c) { c.cx = 1e308; }) == "cx");
  CHECK(key([](auto& c) { c.cy = -1e300; }) == "cy");
  CHECK(key([](auto& c) { c.cx = 1e30; }) == "none");  // absurd but finite: X ~ 1e26 m fits a float
  CHECK(key([](auto& c) { c.focal = 1e-320; }) == "focal");
  CHECK(key([](auto& c) { c.focal = 1e-300; }) == "focal");  // normal, but every depth underflows float
  CHECK(key([](auto& c) { c.focal = 1e300; }) == "focal");   // every depth overflows float
  CHECK(key([](auto& c) { c.focal = 0; }) == "focal");
  CHECK(key([](auto& c) { c.baseline = -0.1; }) == "baseline");
  CHECK(key([](auto& c) { c.baseline = 0; }) == "baseline");
  CHECK(key([](auto& c) { c.doffs = -1e9; }) == "doffs");
  CHECK(key([](auto& c) { c.doffs = -64; }) == "doffs");  // d + doffs <= 0 even at d = D
  CHECK(key([](auto& c) { c.doffs = -63.5; }) == "none");
  CHECK(key([](auto& c) { c.cx = std::numeric_limits<double>::infinity(); }) == "cx");
  CHECK(key([](auto& c) { c.doffs = std::numeric_limits<double>::quiet_NaN(); }) == "doffs");

  // The calib.txt reader refuses subnormal focal lengths and baselines outright.
  const std::string tail = "\ndoffs=0\n";
  CHECK_THROWS_WITH(io::parse_middlebury_calib("cam0=[1e-320 0 10; 0 1e-320 10; 0 0 1]\nbaseline=100" + tail, "c"),
                    Catch::Contains("key 'cam0' focal length is too small"));
  CHECK_THROWS_WITH(io::parse_middlebury_calib("cam0=[1000 0 10; 0 1000 10; 0 0 1]\nbaseline=1e-320" + tail, "c"),
                    Catch::Contains("key 'baseline' is too small"));
}

TEST_CASE("write_ply: a point beyond float is left out, not written as inf", "[files][outputs]") {
  TempDir t;
  io::StereoCalibration c;
  c.focal = 1, c.baseline = 1, c.cx = 0, c.cy = 0;
  cv::Mat depth(1, 3, CV_32F), bgr(1, 3, CV_8UC3, cv::Scalar(1, 2, 3));
  depth.at<float>(0, 0) = 2.f;    // X = 0
  depth.at<float>(0, 1) = 3e38f;  // X = 3e38: finite
  depth.at<float>(0, 2) = 3e38f;  // X = 6e38: beyond float
  CHECK(io::write_ply(t / "p.ply", depth, bgr, c, false) == 2);
  const std::string ply = slurp(t / "p.ply");
  CHECK(ply.find("element vertex 2\n") != std::string::npos);
  CHECK(ply.find("inf") == std::string::npos);
}

TEST_CASE("cli: --cx 1e308, --focal 1e-320 or calib.txt doffs=-1e9 are refused before loading, naming it", "[files][cli]") {
  TempDir t;
  const std::string out = t / "d.pfm", z = t / "z.pfm";
  const std::string geo = "--depth '" + z + "' --ply '" + (t / "p.ply") + "' ";
  expect_error(infer_args(kBasic, kLeft, out, geo + "--focal 1000 --baseline 0.1 --cx 1e308"), "--cx = 1e+308 px puts", out);
  expect_error(infer_args(kBasic, kLeft, out, geo + "--focal 1e-320 --baseline 0.1"), "--focal must be a positive", out);
  expect_error(infer_args(kBasic, kLeft, out, geo + "--focal 1000 --baseline 0.1 --doffs -1e9"),
               "--doffs = -1e+09 px makes d + doffs <= 0 for every disparity 0..64", out);
  std::ofstream(t / "calib.txt") << "cam0=[3979.911 0 1e308; 0 3979.911 100; 0 0 1]\nbaseline=193.001\n";
  expect_error(infer_args(kBasic, kLeft, out, geo + "--calib '" + (t / "calib.txt") + "'"),
               "calibration '" + (t / "calib.txt") + "': key 'cam0' (cx) = 1e+308 px", out);
  std::ofstream(t / "calib.txt") << "cam0=[3979.911 0 150; 0 3979.911 100; 0 0 1]\nbaseline=193.001\ndoffs=-1e9\n";
  expect_error(infer_args(kBasic, kLeft, out, geo + "--calib '" + (t / "calib.txt") + "'"), "key 'doffs' = -1e+09 px", out);
  // Checked before the weights are read: a missing checkpoint is not what is reported.
  expect_error(infer_args(t / "none.tar", kLeft, out, geo + "--focal 1000 --baseline 0.1 --cx 1e308"), "--cx", out);
  CHECK_FALSE(fs::exists(z));
}

TEST_CASE("cli: eval with a FIFO as a scene's image or calib.txt skips the scene, no hang", "[files][cli]") {
  TempDir t;
  const fs::path scene = t.path / "Scene";
  fs::create_directories(scene);
  make_fifo((scene / "im0.png").string());
  make_fifo((scene / "calib.txt").string());
  fs::copy_file(kRight, scene / "im1.png");
  const std::vector<float> gt(300 * 250, 10.f);
  io::write_pfm((scene / "disp0GT.pfm").string(), 250, 300, gt.data());
  test::CliResult r = test::run_cli("eval --dataset middlebury --root '" + t.path.string() + "' --weights '" + kBasic +
                                        "' --max-disparity 64",
                                    kTimeout);
  INFO(r.out << r.err);
  CHECK(r.code == 3);
  // The only scene is unusable, so eval stops before loading the model, naming it.
  CHECK(r.err.find("no sample can be evaluated: Scene: missing left image '" + (scene / "im0.png").string() + "'") !=
        std::string::npos);
  CHECK(S_ISFIFO(lstat_mode((scene / "im0.png").string())));
}
