// PathGuard: an output that is one of the run's inputs, or another output, under any spelling.
#include <unistd.h>

#include <catch2/catch.hpp>
#include <filesystem>
#include <fstream>

#include "cli/path_guard.hpp"
#include "cli_util.hpp"
#include "psmnet/error.hpp"

namespace fs = std::filesystem;
using psmnet::cli::file_identity;
using psmnet::cli::PathGuard;

namespace {

// The guard's message when output(out_flag, out) follows input/output(first_flag, first); "" when accepted.
std::string refusal(const std::string& first_flag, const std::string& first, bool first_is_output,
                    const std::string& out_flag, const std::string& out) {
  PathGuard g;
  if (first_is_output)
    g.output(first_flag, first);
  else
    g.input(first_flag, first);
  try {
    g.output(out_flag, out);
  } catch (const psmnet::Error& e) {
    CHECK(e.code() == psmnet::ErrorCode::InvalidArgument);
    return e.what();
  }
  return "";
}

}  // namespace

TEST_CASE("path guard: one file under any spelling is refused, naming both flags", "[cli][path_guard]") {
  psmnet::test::TempDir t;
  { std::ofstream(t / "left.png") << "image"; }
  { std::ofstream(t / "other.png") << "image"; }
  fs::create_directories(t / "sub");
  fs::create_symlink(t / "left.png", t / "link.png");
  fs::create_hard_link(t / "left.png", t / "hard.png");
  fs::create_directory_symlink(t / "sub", t / "subl");

  // The same spelling.
  std::string m = refusal("--left", t / "left.png", false, "--out", t / "left.png");
  CHECK(m.find("--out '" + (t / "left.png") + "'") != std::string::npos);
  CHECK(m.find("--left '" + (t / "left.png") + "'") != std::string::npos);
  CHECK(m.find("must not overwrite an input") != std::string::npos);
  // "./x" against "x", "sub/../x", a symlink, a hard link: the same inode.
  CHECK_FALSE(refusal("--left", t / "left.png", false, "--out", (t.path / "." / "left.png").string()).empty());
  CHECK_FALSE(refusal("--left", t / "left.png", false, "--out", (t.path / "sub" / ".." / "left.png").string()).empty());
  CHECK_FALSE(refusal("--left", t / "link.png", false, "--out", t / "left.png").empty());
  CHECK_FALSE(refusal("--right", t / "left.png", false, "--color", t / "hard.png").empty());
  // A relative spelling of an absolute path (the tests run in some other folder: chdir to the file's).
  {
    const fs::path cwd = fs::current_path();
    fs::current_path(t.path);
    CHECK_FALSE(refusal("--left", "left.png", false, "--out", t / "left.png").empty());
    CHECK_FALSE(refusal("--left", "./left.png", false, "--out", "left.png").empty());
    fs::current_path(cwd);
  }

  // Two outputs that do not exist yet: by normalised absolute path, folder symlinks resolved.
  m = refusal("--out", t / "d.png", true, "--color", (t.path / "sub" / ".." / "d.png").string());
  CHECK(m.find("--color") != std::string::npos);
  CHECK(m.find("--out") != std::string::npos);
  CHECK(m.find("two outputs of one run cannot share a file") != std::string::npos);
  CHECK_FALSE(refusal("--out", t / "sub/d.png", true, "--color", t / "subl/d.png").empty());
  CHECK_FALSE(refusal("--out", t / "new.png", true, "--color", (t.path / "." / "new.png").string()).empty());

  // Different files are accepted; so are two inputs that are one file (both are only read).
  CHECK(refusal("--left", t / "left.png", false, "--out", t / "other.png").empty());
  CHECK(refusal("--left", t / "left.png", false, "--out", t / "left.pfm").empty());
  CHECK(refusal("--out", t / "d.png", true, "--color", t / "sub/d.png").empty());
  PathGuard g;
  g.input("--left", t / "left.png");
  g.input("--right", t / "link.png");
  g.input("--calib", "");
  CHECK_NOTHROW(g.output("--out", t / "disp.pfm"));
  CHECK_NOTHROW(g.output("--color", ""));  // an output not asked for
  CHECK_NOTHROW(g.output("--depth", ""));
  CHECK_THROWS_AS(g.output("--ply", t / "disp.pfm"), psmnet::Error);

  // The identity itself: inode for files that exist, path for files that do not.
  CHECK(file_identity(t / "left.png") == file_identity(t / "hard.png"));
  CHECK(file_identity(t / "left.png") != file_identity(t / "other.png"));
  CHECK(file_identity(t / "nope.png").rfind("path:", 0) == 0);
  CHECK(file_identity(t / "left.png").rfind("path:", 0) == std::string::npos);
}

TEST_CASE("path guard: devices and standard output are written through, so outputs may share them", "[cli][path_guard]") {
  CHECK(refusal("--out", "/dev/null", true, "--color", "/dev/null").empty());
  CHECK(refusal("--json", "-", true, "--out", "-").empty());
  // A regular file is still one file for two outputs.
  psmnet::test::TempDir t;
  { std::ofstream(t / "d.png") << "old"; }
  CHECK_FALSE(refusal("--out", t / "d.png", true, "--color", t / "d.png").empty());
}
