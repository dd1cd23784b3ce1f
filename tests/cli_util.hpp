// Running the psmnet-cl binary from tests: scratch folders, captured stdout/stderr and exit code, and the
// bad-input rule (non-zero exit, exactly one stderr line naming the problem, no output file left).
#pragma once
#include <sys/wait.h>
#include <unistd.h>

#include <catch2/catch.hpp>
#include <cstdlib>
#include <filesystem>
#include <iterator>
#include <fstream>
#include <sstream>
#include <string>

#include "io/array_io.hpp"
#include "test_util.hpp"

namespace psmnet::test {

inline std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// A scratch folder per use, removed at the end.
struct TempDir {
  std::filesystem::path path;
  TempDir() {
    static int counter = 0;
    path = std::filesystem::temp_directory_path() /
           ("psmnet_test_" + std::to_string(getpid()) + "_" + std::to_string(counter++));
    std::filesystem::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  std::string operator/(const std::string& name) const { return (path / name).string(); }
  std::size_t count() const {
    return std::size_t(std::distance(std::filesystem::directory_iterator(path), std::filesystem::directory_iterator()));
  }
};

struct CliResult {
  int code = -1;
  std::string out, err;
};

// env: "NAME=value ..." put before the command.
inline CliResult run_cli(const std::string& args, const std::string& env = "") {
  TempDir t;
  std::string cmd = env + " '" + PSMNET_CLI_PATH + "' " + args + " >'" + (t / "out") + "' 2>'" + (t / "err") + "'";
  int status = std::system(cmd.c_str());
  CliResult r;
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = slurp(t / "out");
  r.err = slurp(t / "err");
  return r;
}

inline int count_lines(const std::string& s) {
  int n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

// Neither out_file nor a temporary beside it exists.
inline void check_no_output(const std::string& out_file) {
  namespace fs = std::filesystem;
  CHECK_FALSE(fs::exists(out_file));
  for (auto& e : fs::directory_iterator(fs::path(out_file).parent_path()))
    CHECK(e.path().filename().string().rfind(fs::path(out_file).filename().string(), 0) != 0);
}

// A failing run: exit code `code` (or any code in 1..127 when code is 0), exactly one stderr line
// containing `phrase`, and no output file when out_file is given.
inline CliResult expect_cli_error(const std::string& args, int code, const std::string& phrase,
                                  const std::string& out_file = "", const std::string& env = "") {
  CliResult r = run_cli(args, env);
  INFO(env << " psmnet-cl " << args << "\nstderr: " << r.err);
  if (code)
    CHECK(r.code == code);
  else
    CHECK((r.code > 0 && r.code < 128));
  CHECK(count_lines(r.err) == 1);
  CHECK(r.err.find(phrase) != std::string::npos);
  if (!out_file.empty()) check_no_output(out_file);
  return r;
}

// The disparity PFM of the sample pair (crop_left/right.png, the stackhourglass test checkpoint, D = 64)
// against its PyTorch reference at the golden tolerances; the file's contents, for further checks.
inline io::FloatArray check_sample_disparity(const std::string& pfm_path) {
  const io::FloatArray want = io::read_npy(std::string(PSMNET_TEST_DATA) + "/sh_small_disp.npy");
  io::FloatArray got = io::read_pfm(pfm_path);
  REQUIRE(got.shape == want.shape);
  const Diff d = compare(got.data, want.data);
  CHECK(d.mean_abs <= 1e-3);
  CHECK(d.max_abs <= 2e-2);
  return got;
}

}  // namespace psmnet::test
