// psmnet-cl against hostile and unusual input: inputs the device cannot hold, images that declare huge
// sizes or are empty, image formats that must work (grey, 16-bit, RGBA), injected OpenCL failures, a
// failing output write, and determinism across PoCL thread counts. Failures: one line, exit code of the
// error's kind, no output file (nor a temporary beside it).
#include <sys/wait.h>
#include <unistd.h>

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "cli_util.hpp"

namespace fs = std::filesystem;
using namespace psmnet;

namespace {

const std::string kData = PSMNET_TEST_DATA;
const std::string kSh = kData + "/psmnet_stackhourglass_seed1.tar";
const std::string kLeft = kData + "/crop_left.png";
const std::string kRight = kData + "/crop_right.png";
constexpr int kInputExit = 3, kDeviceExit = 5;  // src/cli/main.cpp: ExitCode

using test::slurp;
using test::TempDir;
using Result = test::CliResult;

Result run(const std::string& args, const std::string& env = "") { return test::run_cli(args, env); }
void no_output(const std::string& out_file) { test::check_no_output(out_file); }
Result expect_error(const std::string& args, int code, const std::string& phrase, const std::string& out_file,
                    const std::string& env = "") {
  return test::expect_cli_error(args, code, phrase, out_file, env);
}

std::string infer_args(const std::string& left, const std::string& right, const std::string& out,
                       const std::string& extra = "--max-disparity 64") {
  return "infer --weights '" + kSh + "' --left '" + left + "' --right '" + right + "' --out '" + out + "' " + extra;
}

// The disparity psmnet-cl writes for a pair, as the raw .npy bytes (bit-exact comparisons).
std::string disparity_bytes(const std::string& left, const std::string& right, const TempDir& t,
                            const std::string& name, const std::string& env = "") {
  Result r = run(infer_args(left, right, t / name), env);
  INFO(env << " stderr: " << r.err);
  REQUIRE(r.code == 0);
  std::string bytes = slurp(t / name);
  REQUIRE(bytes.size() > 300 * 250 * 4);
  return bytes;
}

// PNG by hand: signature, IHDR declaring w x h (8-bit RGB), a tiny IDAT, IEND; CRCs computed here.
std::uint32_t crc32(const std::string& s) {
  std::uint32_t c = 0xffffffffu;
  for (unsigned char b : s) {
    c ^= b;
    for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xedb88320u & (0u - (c & 1u)));
  }
  return ~c;
}
std::string be32(std::uint32_t v) {
  std::string s(4, '\0');
  for (int i = 0; i < 4; ++i) s[i] = char(v >> (24 - 8 * i));
  return s;
}
std::string chunk(const std::string& type, const std::string& data) {
  return be32(std::uint32_t(data.size())) + type + data + be32(crc32(type + data));
}
void write_declared_png(const std::string& path, std::uint32_t w, std::uint32_t h) {
  const std::string ihdr = be32(w) + be32(h) + std::string("\x08\x02\x00\x00\x00", 5);
  const std::string idat("\x78\x9c\x03\x00\x00\x00\x00\x01", 8);  // zlib of nothing
  std::ofstream(path, std::ios::binary) << std::string("\x89PNG\r\n\x1a\n", 8) + chunk("IHDR", ihdr) +
                                               chunk("IDAT", idat) + chunk("IEND", "");
}

}  // namespace

TEST_CASE("cli: an input the device cannot hold even in bands fails at once with what would fit", "[cli][hardening]") {
  TempDir t;
  cv::Mat big(3000, 4000, CV_8UC3);
  for (int y = 0; y < big.rows; ++y) big.row(y).setTo(cv::Scalar(y % 256, 128, 255 - y % 256));
  REQUIRE(cv::imwrite(t / "l.png", big));
  REQUIRE(cv::imwrite(t / "r.png", big));
  const std::string out = t / "d.pfm";
  // Under 1 GiB not even the feature net of the whole image fits: refused before any work, one line.
  Result r = expect_error(infer_args(t / "l.png", t / "r.png", out, "--max-memory 1G"), kDeviceExit,
                          "a 4000x3000 input at max disparity 192 does not fit ", out);
  CHECK(r.err.find("within the budget of 1.0 GiB even in bands: the feature net of the whole image needs ") !=
        std::string::npos);
  CHECK(r.err.find("the largest input of this aspect ratio that fits whole is ") != std::string::npos);
  // plan says the same, and without a budget what will run: the whole image does not fit, bands do.
  Result p = run("plan --height 3000 --width 4000 --max-memory 1G");
  CHECK(p.code == 0);
  CHECK(p.out.find("execution:    does not fit: a 4000x3000 input at max disparity 192 does not fit ") != std::string::npos);
  Result banded = run("plan --height 3000 --width 4000");
  INFO(banded.out << banded.err);
  CHECK(banded.code == 0);
  CHECK(banded.out.find("  execution:    runs in ") != std::string::npos);
  CHECK(banded.out.find("  bands:        ") != std::string::npos);
  CHECK(run("plan --height 250 --width 300 --max-disparity 64").out.find(": fits\n") != std::string::npos);
  // Beyond the kernels' int indexing but inside the 32768-pixel limit: a verdict with its JSON, exit 0.
  for (const char* side : {"20000", "32768"}) {
    Result j = run(std::string("plan --height ") + side + " --width " + side + " --json");
    INFO(j.out << j.err);
    CHECK(j.code == 0);
    CHECK(j.err.empty());
    const auto doc = nlohmann::json::parse(j.out);
    CHECK(doc.at("fits_device") == false);
    CHECK(doc.at("arena_bytes").is_null());
    const std::string problem = doc.at("fit_problem").get<std::string>();
    CHECK(problem.find("is more than the kernels can address with 32-bit offsets") != std::string::npos);
    CHECK(problem.find("the largest input of this aspect ratio that fits") != std::string::npos);
    CHECK(problem.find("workspace") == std::string::npos);
  }
  Result text = run("plan --height 20000 --width 20000");
  CHECK(text.code == 0);
  CHECK(text.out.find("does not fit: a 20000x20000 input at max disparity 192 is more than the kernels can address") !=
        std::string::npos);
}

TEST_CASE("cli: an empty POCL_CACHE_DIR is one line, not PoCL's abort", "[cli][hardening]") {
  TempDir t;
  Result d = run("devices", "POCL_CACHE_DIR=");
  CHECK(d.code == kDeviceExit);
  CHECK(d.err == "psmnet-cl: POCL_CACHE_DIR is set but empty (PoCL aborts on it): unset it or name a folder\n");
  expect_error(infer_args(kData + "/crop_left.png", kData + "/crop_right.png", t / "d.pfm"), kDeviceExit,
               "POCL_CACHE_DIR is set but empty", t / "d.pfm", "POCL_CACHE_DIR=");
}

TEST_CASE("cli: a PSMNET_DEVICE_MEMORY that is not a positive byte count is one line", "[cli][hardening]") {
  for (const char* bad : {"abc", "0", "1G", "-5", "99999999999999999999"}) {
    Result d = run("devices", std::string("PSMNET_DEVICE_MEMORY='") + bad + "'");
    INFO(bad << ": " << d.err);
    CHECK(d.code == kDeviceExit);
    CHECK(d.err == "psmnet-cl: PSMNET_DEVICE_MEMORY must be a positive number of bytes, got \"" + std::string(bad) +
                       "\"\n");
  }
}

TEST_CASE("cli: hostile images get one line and no output", "[cli][hardening]") {
  TempDir t;
  const std::string out = t / "d.pfm";
  // Sizes declared in a 57-byte header: above OpenCV's own 2^30-pixel cap, and above ours only.
  write_declared_png(t / "huge.png", 100000, 100000);
  expect_error(infer_args(t / "huge.png", kRight, out), kInputExit, "declares an image larger than the decode cap", out);
  write_declared_png(t / "16k.png", 16384, 16384);
  expect_error(infer_args(kLeft, t / "16k.png", out), kInputExit, "declares an image larger than the decode cap", out);
  // Real pixels, 100000 x 1: wider than 32768.
  REQUIRE(cv::imwrite(t / "wide.png", cv::Mat(1, 100000, CV_8UC3, cv::Scalar(1, 2, 3))));
  expect_error(infer_args(t / "wide.png", t / "wide.png", out), kInputExit, "declares an image larger than the decode cap", out);
  // Empty; truncated (decoder messages become part of the one line); 1x1.
  { std::ofstream(t / "empty.png"); }
  expect_error(infer_args(t / "empty.png", kRight, out), kInputExit, "is empty (0 bytes)", out);
  {
    std::string png = slurp(kLeft);
    std::ofstream(t / "cut.png", std::ios::binary) << png.substr(0, png.size() / 2);
  }
  expect_error(infer_args(t / "cut.png", kRight, out), kInputExit, "is not a readable image", out);
  REQUIRE(cv::imwrite(t / "one.png", cv::Mat(1, 1, CV_8UC3, cv::Scalar(9, 9, 9))));
  expect_error(infer_args(t / "one.png", t / "one.png", out), kInputExit, "below 256x256", out);
}

TEST_CASE("cli: a 16-bit image (8-bit x 257) gives the disparity of the 8-bit image, bit for bit", "[cli][hardening]") {
  TempDir t;
  const cv::Mat l8 = cv::imread(kLeft, cv::IMREAD_COLOR), r8 = cv::imread(kRight, cv::IMREAD_COLOR);
  cv::Mat l16, r16;
  l8.convertTo(l16, CV_16UC3, 257.0);  // v * 257: high byte v, what IMREAD_COLOR keeps
  r8.convertTo(r16, CV_16UC3, 257.0);
  REQUIRE(cv::imwrite(t / "l16.png", l16));
  REQUIRE(cv::imwrite(t / "r16.png", r16));
  REQUIRE(cv::imread(t / "l16.png", cv::IMREAD_UNCHANGED).type() == CV_16UC3);
  // What the CLI decodes is byte-identical to the 8-bit BGR image, and so is the disparity.
  CHECK(cv::norm(cv::imread(t / "l16.png", cv::IMREAD_COLOR), l8, cv::NORM_INF) == 0);
  CHECK(disparity_bytes(t / "l16.png", t / "r16.png", t, "16.npy") == disparity_bytes(kLeft, kRight, t, "bgr.npy"));
}

TEST_CASE("cli: an RGBA image with opaque alpha gives the disparity of the BGR image, bit for bit", "[cli][hardening]") {
  TempDir t;
  const cv::Mat l8 = cv::imread(kLeft, cv::IMREAD_COLOR), r8 = cv::imread(kRight, cv::IMREAD_COLOR);
  cv::Mat l4, r4;
  cv::cvtColor(l8, l4, cv::COLOR_BGR2BGRA);  // alpha 255
  cv::cvtColor(r8, r4, cv::COLOR_BGR2BGRA);
  REQUIRE(cv::imwrite(t / "l4.png", l4));
  REQUIRE(cv::imwrite(t / "r4.png", r4));
  REQUIRE(cv::imread(t / "l4.png", cv::IMREAD_UNCHANGED).type() == CV_8UC4);
  CHECK(cv::norm(cv::imread(t / "l4.png", cv::IMREAD_COLOR), l8, cv::NORM_INF) == 0);
  CHECK(disparity_bytes(t / "l4.png", t / "r4.png", t, "rgba.npy") == disparity_bytes(kLeft, kRight, t, "bgr.npy"));
}

TEST_CASE("cli: a grey image gives the disparity of the grey image replicated to 3 channels", "[cli][hardening]") {
  TempDir t;
  cv::Mat lg = cv::imread(kLeft, cv::IMREAD_GRAYSCALE), rg = cv::imread(kRight, cv::IMREAD_GRAYSCALE);
  cv::Mat l3, r3;
  cv::cvtColor(lg, l3, cv::COLOR_GRAY2BGR);
  cv::cvtColor(rg, r3, cv::COLOR_GRAY2BGR);
  REQUIRE(cv::imwrite(t / "lg.png", lg));
  REQUIRE(cv::imwrite(t / "rg.png", rg));
  REQUIRE(cv::imwrite(t / "l3.png", l3));
  REQUIRE(cv::imwrite(t / "r3.png", r3));
  REQUIRE(cv::imread(t / "lg.png", cv::IMREAD_UNCHANGED).channels() == 1);
  CHECK(disparity_bytes(t / "lg.png", t / "rg.png", t, "grey.npy") == disparity_bytes(t / "l3.png", t / "r3.png", t, "bgr.npy"));
}

TEST_CASE("cli: an OpenCL failure during inference is one line with the device exit code", "[cli][hardening]") {
  TempDir t;
  const std::string out = t / "d.npy";
  expect_error(infer_args(kLeft, kRight, out), kDeviceExit, "clEnqueueNDRangeKernel(dres2.conv3.0)", out,
               "PSMNET_INJECT_CL_ERROR=dres2.conv3.0");
  Result r = expect_error(infer_args(kLeft, kRight, out), kDeviceExit, "clFinish", out, "PSMNET_INJECT_CL_ERROR=clFinish");
  CHECK(r.err.find("CL_OUT_OF_RESOURCES") != std::string::npos);
  CHECK(r.err.find("inference (one of them failed on the device)") != std::string::npos);
}

TEST_CASE("cli: an output that cannot be written is one line and leaves no temporary", "[cli][hardening]") {
  TempDir t;
  fs::create_directories(t / "d.pfm");
  Result r = run(infer_args(kLeft, kRight, t / "d.pfm"));
  INFO(r.err);
  CHECK(r.code == kInputExit);
  CHECK(test::count_lines(r.err) == 1);
  CHECK(r.err.find("--out '" + (t / "d.pfm") + "' is a directory") != std::string::npos);
  CHECK(fs::is_directory(t / "d.pfm"));
  for (auto& e : fs::directory_iterator(t.path)) CHECK(e.path().filename() == "d.pfm");
}

TEST_CASE("cli: PoCL's thread count does not change the disparity", "[cli][hardening]") {
  // PoCL 3.1 names the pthread device's thread limit POCL_MAX_PTHREAD_COUNT (POCL_CPU_MAX_CU_COUNT in 4.x).
  TempDir t;
  CHECK(disparity_bytes(kLeft, kRight, t, "t1.npy", "POCL_MAX_PTHREAD_COUNT=1 POCL_CPU_MAX_CU_COUNT=1") ==
        disparity_bytes(kLeft, kRight, t, "t2.npy", "POCL_MAX_PTHREAD_COUNT=2 POCL_CPU_MAX_CU_COUNT=2"));
}
