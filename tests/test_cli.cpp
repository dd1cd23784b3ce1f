// The psmnet-cl command as a user runs it: outputs in every format, and bad input. Every bad input must
// give a one-line message naming the problem, a non-zero exit and no output file.
#include <sys/wait.h>
#include <unistd.h>

#include <catch2/catch.hpp>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "io/array_io.hpp"
#include "cli_util.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using namespace psmnet;

namespace {

using test::slurp;
using test::TempDir;
using Result = test::CliResult;

Result run(const std::string& args) { return test::run_cli(args); }

// A failing run: non-zero exit (not a crash), exactly one line on stderr containing `phrase`, no output file.
void expect_error(const std::string& args, const std::string& phrase, const std::string& out_file = "") {
  test::expect_cli_error(args, 0, phrase, out_file);
}

const std::string kData = PSMNET_TEST_DATA;
const std::string kSh = kData + "/psmnet_stackhourglass_seed1.tar";
const std::string kBasic = kData + "/psmnet_basic_seed1.tar";
const std::string kLeft = kData + "/crop_left.png";
const std::string kRight = kData + "/crop_right.png";

std::string infer_args(const std::string& weights, const std::string& left, const std::string& right,
                       const std::string& out, const std::string& extra = "") {
  return "infer --weights '" + weights + "' --left '" + left + "' --right '" + right + "' --out '" + out + "' " + extra;
}

}  // namespace

TEST_CASE("cli: infer writes pfm, png and npy equal to the reference", "[cli]") {
  TempDir t;
  Result r = run(infer_args(kSh, kLeft, kRight, t / "d.pfm", "--max-disparity 64"));
  INFO(r.err);
  REQUIRE(r.code == 0);
  const io::FloatArray pfm = test::check_sample_disparity(t / "d.pfm");

  REQUIRE(run(infer_args(kSh, kLeft, kRight, t / "d.npy", "--max-disparity 64")).code == 0);
  CHECK(io::read_npy(t / "d.npy").data == pfm.data);

  REQUIRE(run(infer_args(kSh, kLeft, kRight, t / "d.png", "--max-disparity 64")).code == 0);
  cv::Mat png = cv::imread(t / "d.png", cv::IMREAD_UNCHANGED);
  REQUIRE(png.type() == CV_16UC1);
  REQUIRE(png.rows == 250);
  REQUIRE(png.cols == 300);
  for (int y = 0; y < png.rows; y += 37)
    for (int x = 0; x < png.cols; x += 41)
      CHECK(png.at<uint16_t>(y, x) == uint16_t(std::lround(pfm.data[y * 300 + x] * 256.0f)));
}

TEST_CASE("cli: infer at max disparity 320, above the regression's default 64 coarse levels", "[cli]") {
  TempDir t;
  Result r = run(infer_args(kSh, kLeft, kRight, t / "d320.pfm", "--max-disparity 320"));
  INFO(r.err);
  REQUIRE(r.code == 0);
  io::FloatArray d = io::read_pfm(t / "d320.pfm");
  REQUIRE(d.shape == std::vector<int>{250, 300});
  // A softmax-weighted mean of 0..319: finite and inside that range everywhere.
  for (float v : d.data) {
    REQUIRE(std::isfinite(v));
    REQUIRE(v >= 0.f);
    REQUIRE(v <= 319.f);
  }
}

TEST_CASE("cli: plan prints the memory plan as JSON", "[cli]") {
  Result r = run("plan --height 384 --width 1248 --max-disparity 192 --json");
  REQUIRE(r.code == 0);
  auto j = nlohmann::json::parse(r.out);
  CHECK(j.size() == 9);
  CHECK(j["precision"] == "fp32");
  for (const char* k : {"arena_bytes", "lower_bound_bytes", "unshared_bytes", "weights_bytes", "device", "fits_device",
                        "fit_problem", "execution"})
    CHECK(j.contains(k));
  CHECK(j["execution"]["summary"] == "runs whole");
  CHECK(j["execution"]["fits_whole"] == true);
  CHECK(j["execution"]["bands"] == 0);
  double arena = j["arena_bytes"], lower = j["lower_bound_bytes"], weights = j["weights_bytes"];
  CHECK(arena <= 1.05 * lower);
  CHECK(arena + weights <= 1.2e9);
  // weights: 5,224,768 parameters + BatchNorm statistics folded away = float32 weights and biases, where
  // the 3,207,168 3x3 weights of the Winograd layers (layer2-4, lastconv.0) are held as 6x6 = 4x as many,
  // and so are the 829,440 3x3x3 weights of the 3D Winograd layers (6 x 32->32, 6 x 64->64: 3 x 6x6 each),
  // which keep their direct weights too (each graph runs them either way).
  const double floats = 5224768.0 + 3 * 3207168.0 + 4 * 829440.0;
  CHECK(weights > floats * 4 * 0.99);
  CHECK(weights < floats * 4 * 1.01);
  // fp16 storage: most of the 3D part in half, arena + weights at most 0.4 GB at this size.
  Result h = run("plan --height 384 --width 1248 --max-disparity 192 --precision fp16-storage --json");
  REQUIRE(h.code == 0);
  auto jh = nlohmann::json::parse(h.out);
  CHECK(jh["precision"] == "fp16-storage");
  CHECK(2 * double(jh["arena_bytes"]) < 1.02 * arena);
  CHECK(double(jh["arena_bytes"]) + double(jh["weights_bytes"]) <= 0.4e9);
  CHECK(run("plan --height 384 --width 1248 --precision fp8").code == 2);
}

TEST_CASE("cli: every subcommand has --help with an example", "[cli]") {
  for (const char* sub : {"devices", "plan", "infer"}) {
    Result r = run(std::string(sub) + " --help");
    INFO(sub);
    CHECK(r.code == 0);
    CHECK(r.out.find("Example: psmnet-cl " + std::string(sub)) != std::string::npos);
  }
  Result r = run("devices");
  CHECK(r.code == 0);
  CHECK(r.out.find("0: ") == 0);
}

TEST_CASE("cli: bad input gets one line, a non-zero exit and no output file", "[cli]") {
  TempDir t;
  const std::string out = t / "disp.pfm";

  // left/right of different sizes
  cv::Mat right = cv::imread(kRight);
  cv::Mat smaller;
  cv::resize(right, smaller, cv::Size(280, 250));
  cv::imwrite(t / "right_280.png", smaller);
  expect_error(infer_args(kSh, kLeft, t / "right_280.png", out), "differ in size", out);

  // padded size below 256x256
  cv::Mat tiny;
  cv::resize(right, tiny, cv::Size(300, 200));
  cv::imwrite(t / "l200.png", tiny);
  cv::imwrite(t / "r200.png", tiny);
  expect_error(infer_args(kSh, t / "l200.png", t / "r200.png", out), "below 256x256", out);

  // max disparity not a positive multiple of 4 (and of 16 for stackhourglass)
  expect_error(infer_args(kSh, kLeft, kRight, out, "--max-disparity 30"), "positive multiple of 4", out);
  expect_error(infer_args(kSh, kLeft, kRight, out, "--max-disparity 0"), "positive multiple of 4", out);
  expect_error(infer_args(kSh, kLeft, kRight, out, "--max-disparity -8"), "positive multiple of 4", out);
  expect_error(infer_args(kSh, kLeft, kRight, out, "--max-disparity 36"), "multiple of 16", out);
  expect_error(infer_args(kSh, kLeft, kRight, out, "--max-disparity abc"), "--max-disparity", out);

  // a file that is not an image; a missing image
  { std::ofstream(t / "text.png") << "this is not an image\n"; }
  expect_error(infer_args(kSh, t / "text.png", kRight, out), "is not a readable image", out);
  expect_error(infer_args(kSh, t / "missing.png", kRight, out), "cannot open image", out);

  // weights: missing, truncated, not a checkpoint, another network, a pickle naming os.system
  expect_error(infer_args(t / "missing.tar", kLeft, kRight, out), "missing.tar", out);
  {
    std::string full = slurp(kBasic);
    std::ofstream(t / "truncated.tar", std::ios::binary) << full.substr(0, full.size() / 2);
  }
  expect_error(infer_args(t / "truncated.tar", kLeft, kRight, out), "truncated.tar", out);
  expect_error(infer_args(kLeft, kLeft, kRight, out), "not a PyTorch checkpoint", out);
  expect_error(infer_args(kData + "/cli/other_network.tar", kLeft, kRight, out), "not a PSMNet checkpoint", out);
  fs::remove("/tmp/psmnet_cli_pwned");
  expect_error(infer_args(kData + "/cli/os_system.tar", kLeft, kRight, out), "os.system", out);
  CHECK_FALSE(fs::exists("/tmp/psmnet_cli_pwned"));
  expect_error(infer_args(kBasic, kLeft, kRight, out, "--model stackhourglass --max-disparity 64"),
               "not the requested stackhourglass", out);

  // unknown device; unknown output format; missing output folder
  expect_error(infer_args(kSh, kLeft, kRight, out, "--device no-such-gpu"), "unknown --device 'no-such-gpu'", out);
  expect_error(infer_args(kSh, kLeft, kRight, out, "--device 7"), "unknown --device '7'", out);
  expect_error(infer_args(kSh, kLeft, kRight, t / "disp.jpg"), "must end in .pfm, .png or .npy", t / "disp.jpg");
  expect_error(infer_args(kSh, kLeft, kRight, t / "no/such/dir/d.pfm"), "does not exist");
  expect_error("infer --left x.png", "--weights");
  expect_error("plan --height 100 --width 300", "below 256x256");
}

TEST_CASE("cli: the first-run helper runs the network last to first, and infer with --build-helper gives the reference", "[cli]") {
  // What infer starts on a cold kernel cache: exit 0, silent (its output goes to /dev/null anyway).
  Result w = run("__warm-kernels --weights '" + kSh + "' --height 250 --width 300 --max-disparity 64");
  INFO(w.err);
  CHECK(w.code == 0);
  CHECK(w.out.empty());
  CHECK(w.err.empty());
  // Internal: not offered in the help.
  CHECK(run("--help").out.find("__warm-kernels") == std::string::npos);

  TempDir t;
  Result r = run(infer_args(kSh, kLeft, kRight, t / "d.pfm", "--max-disparity 64 --build-helper"));
  INFO(r.err);
  REQUIRE(r.code == 0);
  test::check_sample_disparity(t / "d.pfm");
}
