// psmnet-cl never writes over its own inputs or writes two outputs to one file, and refuses every bad
// flag that needs no weights before it reads the checkpoint (a missing checkpoint with a bad flag
// reports the flag).
#include <catch2/catch.hpp>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "cli_util.hpp"

namespace fs = std::filesystem;
using psmnet::test::expect_cli_error;
using psmnet::test::slurp;
using psmnet::test::TempDir;

namespace {

const std::string kData = PSMNET_TEST_DATA;
const std::string kSh = kData + "/psmnet_stackhourglass_seed1.tar";
const std::string kLeft = kData + "/crop_left.png";
const std::string kRight = kData + "/crop_right.png";

std::string q(const std::string& s) { return "'" + s + "'"; }

// A refused run: exit 3, one line naming both flags, and `keep` (an input) byte for byte as before.
void expect_refused(const std::string& args, const std::string& flag_a, const std::string& flag_b,
                    const std::string& keep, const std::string& no_output = "") {
  const std::string before = slurp(keep);
  psmnet::test::CliResult r = expect_cli_error(args, 3, flag_a, no_output);
  CHECK(r.err.find(flag_b) != std::string::npos);
  CHECK(slurp(keep) == before);
}

}  // namespace

TEST_CASE("cli paths: single-pair outputs may not be an input or each other", "[cli][paths]") {
  TempDir t;
  fs::copy_file(kLeft, t / "l.png");
  fs::copy_file(kRight, t / "r.png");
  fs::copy_file(kSh, t / "w.ply");  // a checkpoint under a name --ply accepts
  fs::create_symlink(t / "l.png", t / "link.png");
  fs::create_hard_link(t / "r.png", t / "hard.png");
  const std::string base = "infer --weights " + q(t / "w.ply") + " --max-disparity 64 --left " + q(t / "l.png") +
                           " --right " + q(t / "r.png") + " ";
  // --out over --left: the same spelling, "dir/./x", a symlink; --out over --right through a hard link.
  expect_refused(base + "--out " + q(t / "l.png"), "--out", "--left", t / "l.png");
  expect_refused(base + "--out " + q((t.path / "." / "l.png").string()), "--out", "--left", t / "l.png");
  expect_refused(base + "--out " + q(t / "link.png"), "--out", "--left", t / "l.png");
  expect_refused(base + "--out " + q(t / "hard.png"), "--out", "--right", t / "r.png");
  // An extra output over an input (the weights, the calibration, an image).
  expect_refused(base + "--out " + q(t / "d.pfm") + " --ply " + q(t / "w.ply") + " --focal 100 --baseline 0.1",
                 "--ply", "--weights", t / "w.ply", t / "d.pfm");
  { std::ofstream(t / "calib.pfm") << "cam0=[100 0 150; 0 100 125; 0 0 1]\ndoffs=0\nbaseline=100\n"; }
  expect_refused(base + "--out " + q(t / "d.pfm") + " --depth " + q(t / "calib.pfm") + " --calib " + q(t / "calib.pfm"),
                 "--depth", "--calib", t / "calib.pfm", t / "d.pfm");
  expect_refused(base + "--out " + q(t / "d.pfm") + " --color " + q(t / "r.png"), "--color", "--right", t / "r.png",
                 t / "d.pfm");
  // Two outputs naming one file (neither exists yet): nothing is written.
  expect_refused(base + "--out " + q(t / "d.png") + " --color " + q(t / "d.png"), "--color", "--out", t / "l.png",
                 t / "d.png");
  expect_refused(base + "--out " + q(t / "c.png") + " --confidence " + q((t.path / "." / "c.png").string()),
                 "--confidence", "--out", t / "l.png", t / "c.png");
  CHECK(t.count() == 6);  // l, r, w.ply, link, hard, calib.pfm: nothing new
}

TEST_CASE("cli paths: batch outputs may not be an input", "[cli][paths][batch]") {
  TempDir t;
  fs::create_directories(t / "L");
  fs::create_directories(t / "R");
  for (const char* n : {"a.png", "b.png"}) {
    fs::copy_file(kLeft, t / ("L/" + std::string(n)));
    fs::copy_file(kRight, t / ("R/" + std::string(n)));
  }
  fs::create_directory_symlink(t / "L", t / "Llink");
  const std::string w = "infer --weights " + q(kSh) + " --max-disparity 64 ";
  const std::string dirs = "--left-dir " + q(t / "L") + " --right-dir " + q(t / "R") + " ";
  // --out-dir = --left-dir (and a symlink to it, and a "./" spelling) with png outputs for png inputs.
  expect_refused(w + dirs + "--out-dir " + q(t / "L") + " --format png", "--out-dir", "--left-dir", t / "L/a.png");
  expect_refused(w + dirs + "--out-dir " + q(t / "Llink") + " --format png", "--out-dir", "--left-dir", t / "L/a.png");
  expect_refused(w + dirs + "--out-dir " + q((t.path / "." / "R").string()) + " --format png", "--out-dir", "--right-dir",
                 t / "R/b.png");
  // A list: the outputs land on the right images; an output over the list file itself.
  { std::ofstream(t / "pairs.txt") << "L/a.png R/a.png\nL/b.png R/b.png\n"; }
  expect_refused(w + "--list " + q(t / "pairs.txt") + " --out-dir " + q(t / "R") + " --format png", "--out-dir", "--list",
                 t / "R/a.png");
  fs::create_directories(t / "S");
  fs::copy_file(kLeft, t / "S/left.png");
  fs::copy_file(kRight, t / "S/r.png");
  { std::ofstream(t / "S/left.pfm") << "left.png r.png\n"; }  // a list file named like the output of its pair
  expect_refused(w + "--list " + q(t / "S/left.pfm") + " --out-dir " + q(t / "S"), "--out-dir", "--list",
                 t / "S/left.pfm");
  CHECK(std::distance(fs::directory_iterator(t / "L"), fs::directory_iterator()) == 2);
  CHECK(std::distance(fs::directory_iterator(t / "R"), fs::directory_iterator()) == 2);
}

TEST_CASE("cli paths: eval and bench outputs may not be an input", "[cli][paths]") {
  TempDir t;
  const fs::path k = t.path / "kitti" / "training";
  for (const char* d : {"image_2", "image_3", "disp_occ_0"}) fs::create_directories(k / d);
  fs::copy_file(kLeft, k / "image_2/000000_10.png");
  fs::copy_file(kRight, k / "image_3/000000_10.png");
  fs::copy_file(kRight, k / "disp_occ_0/000000_10.png");
  fs::copy_file(kSh, t / "w.tar");
  const std::string ev = "eval --dataset kitti2015 --root " + q((t.path / "kitti").string()) + " --weights " + q(t / "w.tar") + " ";
  expect_refused(ev + "--json " + q(t / "w.tar"), "--json", "--weights", t / "w.tar");
  expect_refused(ev + "--json " + q((k / "image_2/000000_10.png").string()), "--json", "--root",
                 (k / "image_2/000000_10.png").string());
  expect_refused(ev + "--out-dir " + q(t / "o") + " --json " + q(t / "o/eval.csv"), "--json", "--out-dir", t / "w.tar");
  CHECK_FALSE(fs::exists(t / "o"));
  expect_refused("bench --weights " + q(t / "w.tar") + " --height 256 --width 256 --max-disparity 64 --json " +
                     q((t.path / "." / "w.tar").string()),
                 "--json", "--weights", t / "w.tar");
}

TEST_CASE("cli paths: checks that need no weights come before the checkpoint is read", "[cli][paths]") {
  // The checkpoint does not exist: each run must report its bad flag, not the missing file.
  TempDir t;
  const std::string missing = q(t / "missing.tar");
  cv::Mat right = cv::imread(kRight), tiny, other;
  cv::resize(right, tiny, cv::Size(300, 200));
  cv::resize(right, other, cv::Size(280, 250));
  cv::imwrite(t / "tiny.png", tiny);
  cv::imwrite(t / "other.png", other);
  const std::string pair = "infer --weights " + missing + " --left " + q(kLeft) + " --right " + q(kRight) + " ";
  const std::string one = pair + "--out " + q(t / "d.pfm") + " ";
  expect_cli_error(one + "--max-disparity 30", 3, "positive multiple of 4", t / "d.pfm");
  expect_cli_error(one + "--max-disparity 1040", 3, "above the supported 1024", t / "d.pfm");
  expect_cli_error(one + "--max-disparity 36 --model stackhourglass", 3, "multiple of 16", t / "d.pfm");
  expect_cli_error(one + "--color " + q(t / "c.jpg"), 3, "--color", t / "d.pfm");
  expect_cli_error(pair + "--out " + q(t / "d.png") + " --color " + q(t / "d.png"), 3, "--color", t / "d.png");
  expect_cli_error("infer --weights " + missing + " --left " + q(t / "tiny.png") + " --right " + q(t / "tiny.png") +
                       " --out " + q(t / "d.pfm"),
                   3, "below 256x256", t / "d.pfm");
  expect_cli_error("infer --weights " + missing + " --left " + q(kLeft) + " --right " + q(t / "other.png") + " --out " +
                       q(t / "d.pfm"),
                   3, "differ in size", t / "d.pfm");
  // Batch: the flags are refused before the checkpoint, not once per pair after it.
  fs::create_directories(t / "L");
  fs::create_directories(t / "R");
  fs::copy_file(kLeft, t / "L/a.png");
  fs::copy_file(kRight, t / "R/a.png");  // its own folder: one folder on both sides is refused by itself
  const std::string batch = "infer --weights " + missing + " --left-dir " + q(t / "L") + " --right-dir " + q(t / "R") + " ";
  expect_cli_error(batch + "--out-dir " + q(t / "o") + " --max-disparity 30", 3, "positive multiple of 4");
  expect_cli_error(batch + "--out-dir " + q(t / "o") + " --max-disparity 2048", 3, "1024");
  expect_cli_error(batch + "--out-dir " + q(t / "L") + " --format png", 3, "--out-dir");
  { std::ofstream(t / "file") << "x"; }
  expect_cli_error(batch + "--out-dir " + q(t / "file"), 3, "is a file, not a folder");
  CHECK_FALSE(fs::exists(t / "o"));
  // bench and plan.
  expect_cli_error("bench --weights " + missing + " --height 100 --width 300", 3, "below 256x256");
  expect_cli_error("bench --weights " + missing + " --height 256 --width 256 --max-disparity 1104", 3, "1024");
  expect_cli_error("plan --height 256 --width 256 --max-disparity 1104", 3, "above the supported 1024");
}

TEST_CASE("cli paths: plan --json has the device verdict the text prints", "[cli][paths]") {
  psmnet::test::CliResult ok = psmnet::test::run_cli("plan --height 256 --width 320 --max-disparity 64 --json");
  REQUIRE(ok.code == 0);
  nlohmann::json j = nlohmann::json::parse(ok.out);
  psmnet::test::CliResult text = psmnet::test::run_cli("plan --height 256 --width 320 --max-disparity 64");
  REQUIRE(text.code == 0);
  REQUIRE(j["device"].is_string());
  CHECK(j["fits_device"] == true);
  CHECK(j["fit_problem"] == "");
  CHECK(text.out.find(j["device"].get<std::string>() + ": fits") != std::string::npos);
  // An input no device holds (about 110 GB in one buffer): the verdict and the reason, as the text prints them.
  psmnet::test::CliResult big = psmnet::test::run_cli("plan --height 4000 --width 4000 --max-disparity 1024 --json");
  REQUIRE(big.code == 0);
  nlohmann::json b = nlohmann::json::parse(big.out);
  CHECK(b["fits_device"] == false);
  REQUIRE(b["fit_problem"].is_string());
  CHECK_FALSE(b["fit_problem"].get<std::string>().empty());
  psmnet::test::CliResult big_text = psmnet::test::run_cli("plan --height 4000 --width 4000 --max-disparity 1024");
  CHECK(big_text.out.find("does not fit: " + b["fit_problem"].get<std::string>()) != std::string::npos);
}
