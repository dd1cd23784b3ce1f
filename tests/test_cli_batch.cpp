// psmnet-cl infer over many pairs (two folders, or a list file), the model loaded once.
#include <catch2/catch.hpp>
#include <filesystem>
#include <fstream>

#include "cli_util.hpp"
#include "io/array_io.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using namespace psmnet;

namespace {

const std::string kData = PSMNET_TEST_DATA;
const std::string kSh = kData + "/psmnet_stackhourglass_seed1.tar";
const std::string kLeft = kData + "/crop_left.png";
const std::string kRight = kData + "/crop_right.png";

std::string weights_args() { return "infer --weights '" + kSh + "' --max-disparity 64 "; }

// The reference disparity of the sample pair (sh_small), as in the golden test.
void check_reference(const std::string& pfm_or_npy) {
  io::FloatArray got = pfm_or_npy.size() > 4 && pfm_or_npy.substr(pfm_or_npy.size() - 4) == ".npy"
                           ? io::read_npy(pfm_or_npy)
                           : io::read_pfm(pfm_or_npy);
  io::FloatArray want = io::read_npy(kData + "/sh_small_disp.npy");
  REQUIRE(got.shape == want.shape);
  test::Diff d = test::compare(got.data, want.data);
  CHECK(d.mean_abs <= 1e-3);
  CHECK(d.max_abs <= 2e-2);
}

}  // namespace

TEST_CASE("cli batch: two folders, a missing right image is named and skipped, the others written", "[cli][batch]") {
  test::TempDir t;
  fs::create_directories(t / "L");
  fs::create_directories(t / "R");
  for (const char* n : {"a.png", "b.png", "c.png"}) fs::copy_file(kLeft, t / ("L/" + std::string(n)));
  for (const char* n : {"a.png", "b.png"}) fs::copy_file(kRight, t / ("R/" + std::string(n)));
  { std::ofstream(t / "L/notes.txt") << "not an image name, ignored\n"; }
  test::CliResult r = test::run_cli(weights_args() + "--left-dir '" + (t / "L") + "' --right-dir '" + (t / "R") +
                                    "' --out-dir '" + (t / "out") + "'");
  INFO("stdout: " << r.out << "\nstderr: " << r.err);
  CHECK(r.code == 3);
  CHECK(test::count_lines(r.err) == 1);
  CHECK(r.err.find("1 of 3 pairs skipped") != std::string::npos);
  CHECK(r.out.find("[3/3] c: skipped: no right image named like") != std::string::npos);
  CHECK(r.out.find("Skipped (1):") != std::string::npos);
  CHECK(fs::exists(t / "out/a.pfm"));
  CHECK(fs::exists(t / "out/b.pfm"));
  CHECK_FALSE(fs::exists(t / "out/c.pfm"));
  check_reference(t / "out/a.pfm");
  CHECK(test::slurp(t / "out/a.pfm") == test::slurp(t / "out/b.pfm"));
}

TEST_CASE("cli batch: a list file with relative paths and comments gives what single runs give", "[cli][batch]") {
  test::TempDir t;
  fs::copy_file(kLeft, t / "left0.png");
  fs::copy_file(kRight, t / "right0.png");
  fs::create_directories(t / "sub");
  fs::copy_file(kLeft, t / "sub/left1.png");
  fs::copy_file(kRight, t / "sub/right1.png");
  {
    std::ofstream(t / "pairs.txt") << "# left right\nleft0.png right0.png  # inline comment\n\n"
                                   << "  sub/left1.png   sub/right1.png\t#another\n";
  }
  test::CliResult r = test::run_cli(weights_args() + "--list '" + (t / "pairs.txt") + "' --out-dir '" + (t / "out") +
                                    "' --format npy");
  INFO("stdout: " << r.out << "\nstderr: " << r.err);
  REQUIRE(r.code == 0);
  // The left images lie in two folders: outputs mirror their paths below the list's folder.
  CHECK(r.out.find("[1/2] left0:") != std::string::npos);
  CHECK(r.out.find("[2/2] sub/left1:") != std::string::npos);
  test::CliResult single = test::run_cli(weights_args() + "--left '" + kLeft + "' --right '" + kRight + "' --out '" +
                                         (t / "single.npy") + "'");
  REQUIRE(single.code == 0);
  CHECK(test::slurp(t / "out/left0.npy") == test::slurp(t / "single.npy"));
  CHECK(test::slurp(t / "out/sub/left1.npy") == test::slurp(t / "single.npy"));
  CHECK_FALSE(fs::exists(t / "out/left1.npy"));
  check_reference(t / "out/sub/left1.npy");
}

TEST_CASE("cli batch: same-named left images in different folders give outputs in matching sub-folders", "[cli][batch]") {
  // Middlebury's layout: <scene>/im0.png, <scene>/im1.png.
  test::TempDir t;
  for (const char* scene : {"Adirondack", "Motorcycle"}) {
    fs::create_directories(t / scene);
    fs::copy_file(kLeft, t / (std::string(scene) + "/im0.png"));
    fs::copy_file(kRight, t / (std::string(scene) + "/im1.png"));
  }
  { std::ofstream(t / "pairs.txt") << "Adirondack/im0.png Adirondack/im1.png\nMotorcycle/im0.png Motorcycle/im1.png\n"; }
  test::CliResult r = test::run_cli(weights_args() + "--list '" + (t / "pairs.txt") + "' --out-dir '" + (t / "out") + "'");
  INFO("stdout: " << r.out << "\nstderr: " << r.err);
  REQUIRE(r.code == 0);
  CHECK(r.out.find("[1/2] Adirondack/im0:") != std::string::npos);
  CHECK(r.out.find("[2/2] Motorcycle/im0:") != std::string::npos);
  check_reference(t / "out/Adirondack/im0.pfm");
  CHECK(test::slurp(t / "out/Adirondack/im0.pfm") == test::slurp(t / "out/Motorcycle/im0.pfm"));
  CHECK(std::distance(fs::directory_iterator(t / "out"), fs::directory_iterator()) == 2);

  // A list beside the scenes' folder, naming them through "..": paths below the folder they all share.
  // (Right images missing: both pairs are named and skipped, so no inference is needed to see the names.)
  fs::create_directories(t / "lists");
  { std::ofstream(t / "lists/up.txt") << "../Adirondack/im0.png ../Adirondack/none.png\n../Motorcycle/im0.png ../Motorcycle/none.png\n"; }
  r = test::run_cli(weights_args() + "--list '" + (t / "lists/up.txt") + "' --out-dir '" + (t / "out2") + "'");
  CHECK(r.code == 3);
  CHECK(r.out.find("[1/2] Adirondack/im0: skipped") != std::string::npos);
  CHECK(r.out.find("[2/2] Motorcycle/im0: skipped") != std::string::npos);
}

TEST_CASE("cli batch: bad combinations and list files are one-line errors", "[cli][batch]") {
  test::TempDir t;
  { std::ofstream(t / "one_path.txt") << "left.png\n"; }
  { std::ofstream(t / "dup.txt") << "a/x.png r1.png\na/x.jpg r2.png\n"; }  // one folder, one stem
  const std::string w = weights_args();
  test::expect_cli_error(w + "--left-dir '" + t.path.string() + "' --right-dir '" + t.path.string() + "'", 3, "need --left-dir, --right-dir and --out-dir");
  test::expect_cli_error(w + "--list '" + (t / "missing.txt") + "' --out-dir '" + (t / "o") + "'", 3, "cannot open list file");
  test::expect_cli_error(w + "--list '" + (t / "one_path.txt") + "' --out-dir '" + (t / "o") + "'", 3, "line 1: expected two paths");
  { std::ofstream(t / "three.txt") << "# pairs\na.png b.png c.png # three\n"; }
  test::expect_cli_error(w + "--list '" + (t / "three.txt") + "' --out-dir '" + (t / "o") + "'", 3, "line 2: expected two paths");
  test::expect_cli_error(w + "--list '" + (t / "dup.txt") + "' --out-dir '" + (t / "o") + "'", 3, "would both write 'x.pfm'");
  test::expect_cli_error(w + "--left-dir '" + (t / "nope") + "' --right-dir '" + t.path.string() + "' --out-dir '" + (t / "o") + "'", 3,
                         "does not exist");
  test::expect_cli_error(w + "--list '" + (t / "dup.txt") + "' --out-dir '" + (t / "o") + "' --left '" + kLeft + "'", 3,
                         "not both");
  test::expect_cli_error(w + "--list '" + (t / "dup.txt") + "' --out-dir '" + (t / "o") + "' --color c.png", 3,
                         "use them with a single pair");
  test::expect_cli_error(w + "--left '" + kLeft + "' --right '" + kRight + "'", 3, "infer needs --left, --right and --out");
  // One folder as both sides pairs every image with itself: refused by identity, whatever the spelling.
  fs::create_directories(t / "ld");
  fs::copy_file(kLeft, t / "ld/a.png");
  fs::create_directory_symlink(t / "ld", t / "ld_link");
  for (const std::string& right : {t / "ld", t / "ld/.", t / "ld_link", t / "ld/../ld/"})
    test::expect_cli_error(w + "--left-dir '" + (t / "ld") + "' --right-dir '" + right + "' --out-dir '" + (t / "o") + "'", 3,
                           "' are the same folder: every image would be paired with itself");
  test::expect_cli_error(w + "--list x --out-dir y --format jpg", 2, "--format");
  CHECK_FALSE(fs::exists(t / "o"));
}
