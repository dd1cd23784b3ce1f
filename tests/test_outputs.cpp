// Richer outputs: the library's confidence and float-RGB input, two Models in two threads, and the
// psmnet-cl infer flags --color / --confidence / --depth / --ply with their geometry and bad-flag cases.
#include <sys/wait.h>
#include <unistd.h>

#include <catch2/catch.hpp>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <thread>

#include "cli_util.hpp"
#include "io/array_io.hpp"
#include "io/outputs.hpp"
#include "psmnet/psmnet.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using namespace psmnet;

namespace {

using psmnet::test::slurp;
using psmnet::test::TempDir;
using Result = psmnet::test::CliResult;
Result run_cli(const std::string& args) { return psmnet::test::run_cli(args); }

const std::string kData = PSMNET_TEST_DATA;
const std::string kSh = kData + "/psmnet_stackhourglass_seed1.tar";
const std::string kLeft = kData + "/crop_left.png";
const std::string kRight = kData + "/crop_right.png";

std::string infer_args(const std::string& out, const std::string& extra) {
  return "infer --weights '" + kSh + "' --left '" + kLeft + "' --right '" + kRight + "' --out '" + out +
         "' --max-disparity 64 " + extra;
}

void check_reference(const cv::Mat& disp) {
  io::FloatArray want = io::read_npy(kData + "/sh_small_disp.npy");
  REQUIRE(want.shape == std::vector<int>{disp.rows, disp.cols});
  REQUIRE(disp.isContinuous());
  test::Diff d = test::compare(std::vector<float>(disp.ptr<float>(), disp.ptr<float>() + disp.total()), want.data);
  INFO("disparity vs reference: max |d| " << d.max_abs << ", mean |d| " << d.mean_abs);
  CHECK(d.mean_abs <= 1e-3);
  CHECK(d.max_abs <= 2e-2);
}

InferOptions small() {
  InferOptions o;
  o.max_disparity = 64;
  return o;
}

}  // namespace

TEST_CASE("infer_full: reference disparity and a confidence above 0, at most 1", "[outputs]") {
  Model model(kSh);
  cv::Mat left = cv::imread(kLeft, cv::IMREAD_COLOR), right = cv::imread(kRight, cv::IMREAD_COLOR);
  InferResult r = model.infer_full(left, right, small());
  check_reference(r.disparity);
  REQUIRE(r.confidence.type() == CV_32F);
  REQUIRE(r.confidence.size() == left.size());
  double mn, mx;
  cv::minMaxLoc(r.confidence, &mn, &mx);
  CHECK(mn >= 1.0 / 64 - 1e-6);  // a softmax over 64 levels peaks at 1/64 or more
  CHECK(mx <= 1.0 + 1e-6);
  CHECK(mx > mn);
  CHECK(cv::checkRange(r.confidence));
  // The plan without a confidence gives the same disparity, bit for bit.
  cv::Mat plain = model.infer(left, right, small());
  CHECK(cv::norm(plain, r.disparity, cv::NORM_INF) == 0.0);
}

TEST_CASE("infer: float RGB from 0 to 1 equal to u8 / 255 gives the u8 disparity", "[outputs]") {
  Model model(kSh);
  cv::Mat left = cv::imread(kLeft, cv::IMREAD_COLOR), right = cv::imread(kRight, cv::IMREAD_COLOR);
  cv::Mat want = model.infer(left, right, small());
  cv::Mat lf, rf;
  cv::cvtColor(left, lf, cv::COLOR_BGR2RGB);
  cv::cvtColor(right, rf, cv::COLOR_BGR2RGB);
  // x / 255 as PyTorch's ToTensor computes it (float(v) / 255.0f); convertTo's scale multiplies instead,
  // which is 1 ulp off on some values.
  for (cv::Mat* m : {&lf, &rf}) {
    cv::Mat f(m->size(), CV_32FC3);
    for (int y = 0; y < m->rows; ++y)
      for (int x = 0; x < m->cols * 3; ++x) f.ptr<float>(y)[x] = float(m->ptr<uchar>(y)[x]) / 255.0f;
    *m = f;
  }
  InferResult got = model.infer_full(lf, rf, small());
  INFO("max |d| " << cv::norm(got.disparity, want, cv::NORM_INF));
  CHECK(cv::norm(got.disparity, want, cv::NORM_INF) <= 1e-4);
  // A non-continuous float view (a crop of a bigger image) works too.
  cv::Mat big_l(left.rows + 4, left.cols + 8, CV_32FC3, cv::Scalar(0.5, 0.5, 0.5)), big_r = big_l.clone();
  lf.copyTo(big_l(cv::Rect(3, 2, left.cols, left.rows)));
  rf.copyTo(big_r(cv::Rect(3, 2, left.cols, left.rows)));
  cv::Mat view = model.infer(big_l(cv::Rect(3, 2, left.cols, left.rows)), big_r(cv::Rect(3, 2, left.cols, left.rows)), small());
  CHECK(cv::norm(view, want, cv::NORM_INF) <= 1e-4);
  // Mixed or other types are refused.
  test::expect_invalid([&] { model.infer(left, rf, small()); }, "differ in type");
  cv::Mat gray;
  cv::cvtColor(left, gray, cv::COLOR_BGR2GRAY);
  test::expect_invalid([&] { model.infer(gray, gray, small()); }, "3-channel");
}

TEST_CASE("infer: a float image holding NaN or Inf is refused, naming the image and the pixel", "[outputs]") {
  Model model(kSh);
  cv::Mat left = cv::imread(kLeft, cv::IMREAD_COLOR), right = cv::imread(kRight, cv::IMREAD_COLOR);
  cv::Mat lf, rf;
  cv::cvtColor(left, lf, cv::COLOR_BGR2RGB);
  cv::cvtColor(right, rf, cv::COLOR_BGR2RGB);
  lf.convertTo(lf, CV_32FC3, 1.0 / 255);
  rf.convertTo(rf, CV_32FC3, 1.0 / 255);
  const cv::Mat want = model.infer(lf, rf, small());
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  struct Case {
    bool in_left;
    int x, y, c;
    float v;
    std::string needle;
  };
  const Case cases[] = {{true, 7, 3, 1, nan, "left image holds NaN at (x, y) = (7, 3), channel 1"},
                        {false, left.cols - 1, left.rows - 1, 2, inf,
                         "right image holds +Inf at (x, y) = (" + std::to_string(left.cols - 1) + ", " +
                             std::to_string(left.rows - 1) + "), channel 2"},
                        {true, 0, 0, 0, -inf, "left image holds -Inf at (x, y) = (0, 0), channel 0"}};
  for (const Case& k : cases) {
    INFO(k.needle);
    cv::Mat l = lf.clone(), r = rf.clone();
    (k.in_left ? l : r).at<cv::Vec3f>(k.y, k.x)[k.c] = k.v;
    test::expect_invalid([&] { model.infer(l, r, small()); }, k.needle);
    test::expect_invalid([&] { model.infer_full(l, r, small()); }, k.needle);
    // A non-continuous view is scanned row by row: the bad pixel inside a crop is found, one outside not.
    cv::Mat big(l.rows + 2, l.cols + 4, CV_32FC3, cv::Scalar(0.5, 0.5, 0.5));
    l.copyTo(big(cv::Rect(2, 1, l.cols, l.rows)));
    cv::Mat bigr(big.size(), CV_32FC3, cv::Scalar(0.5, 0.5, 0.5));
    r.copyTo(bigr(cv::Rect(2, 1, r.cols, r.rows)));
    test::expect_invalid([&] { model.infer(big(cv::Rect(2, 1, l.cols, l.rows)), bigr(cv::Rect(2, 1, r.cols, r.rows)), small()); },
                         k.needle);
  }
  // NaN outside the crop is not part of the image.
  cv::Mat big(lf.rows + 2, lf.cols + 4, CV_32FC3, cv::Scalar(nan, nan, nan));
  lf.copyTo(big(cv::Rect(2, 1, lf.cols, lf.rows)));
  // Finite values outside [0, 1] are accepted as they are.
  cv::Mat bright;
  lf.convertTo(bright, CV_32FC3, 2.0, -0.5);  // -0.5 .. 1.5
  CHECK(cv::checkRange(model.infer(bright, rf, small())));
  // The refusals left the Model as it was: the same disparity as before, bit for bit.
  CHECK(cv::norm(model.infer(big(cv::Rect(2, 1, lf.cols, lf.rows)), rf, small()), want, cv::NORM_INF) == 0.0);
  InferResult after = model.infer_full(lf, rf, small());
  CHECK(cv::norm(after.disparity, want, cv::NORM_INF) == 0.0);
}

TEST_CASE("two Models in two threads both give the reference disparity", "[outputs]") {
  cv::Mat left = cv::imread(kLeft, cv::IMREAD_COLOR), right = cv::imread(kRight, cv::IMREAD_COLOR);
  cv::Mat out[2];
  std::string error[2];
  std::vector<std::thread> threads;
  for (int i = 0; i < 2; ++i)
    threads.emplace_back([&, i] {
      try {
        Model m(kSh);
        for (int k = 0; k < 2; ++k) out[i] = m.infer(left, right, small());
      } catch (const std::exception& e) {
        error[i] = e.what();
      }
    });
  for (auto& t : threads) t.join();
  for (int i = 0; i < 2; ++i) {
    INFO("thread " << i << ": " << error[i]);
    REQUIRE(error[i].empty());
    check_reference(out[i]);
  }
}

TEST_CASE("colorize_disparity: image on the left, a colour bar on the right", "[outputs]") {
  cv::Mat d(50, 60, CV_32F);
  for (int y = 0; y < d.rows; ++y)
    for (int x = 0; x < d.cols; ++x) d.at<float>(y, x) = float(x);
  cv::Mat c = io::colorize_disparity(d, 64);
  REQUIRE(c.type() == CV_8UC3);
  CHECK(c.cols == 60 + io::kColorBarWidth);
  CHECK(c.rows == io::kMinColorHeight);
  // The fixed scale: 0 and 64 map to the colormap's ends; the bar holds both, top = max.
  cv::Mat lut(1, 256, CV_8U), lut_c;
  for (int i = 0; i < 256; ++i) lut.at<uchar>(i) = uchar(i);
  cv::applyColorMap(lut, lut_c, cv::COLORMAP_TURBO);
  CHECK(c.at<cv::Vec3b>(0, 0) == lut_c.at<cv::Vec3b>(0));
  const int bar_x = 60 + 6 + 8;
  CHECK(c.at<cv::Vec3b>(8, bar_x) == lut_c.at<cv::Vec3b>(255));
  CHECK(c.at<cv::Vec3b>(c.rows - 9, bar_x) == lut_c.at<cv::Vec3b>(0));
  // Tick labels: dark text pixels right of the bar.
  cv::Mat labels;
  cv::cvtColor(c(cv::Rect(60 + 6 + 16 + 7, 0, io::kColorBarWidth - 29, c.rows)), labels, cv::COLOR_BGR2GRAY);
  CHECK(cv::countNonZero(labels < 128) > 20);
}

TEST_CASE("read_middlebury_calib: the Middlebury 2014 format, mm to metres", "[outputs]") {
  TempDir t;
  std::ofstream(t / "calib.txt") << "cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]\n"
                                    "cam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]\n"
                                    "doffs=131.111\nbaseline=193.001\nwidth=2964\nheight=1988\nndisp=280\n";
  io::StereoCalibration c = io::read_middlebury_calib(t / "calib.txt");
  CHECK(c.focal == Approx(3997.684));
  CHECK(c.cx == Approx(1176.728));
  CHECK(c.cy == Approx(1011.728));
  CHECK(c.doffs == Approx(131.111));
  CHECK(c.baseline == Approx(0.193001));
  std::ofstream(t / "bad1.txt") << "cam0=[3997.684 0 1176.728; 0 3997.684]\nbaseline=193\n";
  test::expect_invalid([&] { io::read_middlebury_calib(t / "bad1.txt"); }, "cam0");
  std::ofstream(t / "bad2.txt") << "cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]\n";
  test::expect_invalid([&] { io::read_middlebury_calib(t / "bad2.txt"); }, "baseline");
  std::ofstream(t / "bad3.txt") << "cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]\nbaseline=abc\n";
  test::expect_invalid([&] { io::read_middlebury_calib(t / "bad3.txt"); }, "baseline");
}

TEST_CASE("parse_middlebury_calib: one reader for eval and infer --calib, strict about what it reads", "[outputs]") {
  const std::string mb2014 =
      "cam0=[3979.911 0 1244.772; 0 3979.911 1019.507; 0 0 1]\n"
      "cam1=[3979.911 0 1369.115; 0 3979.911 1019.507; 0 0 1]\n"
      "doffs=124.343\nbaseline=193.001\nwidth=2964\nheight=1988\nndisp=270\nisint=0\nvmin=23\nvmax=245\n"
      "dyavg=0\ndymax=0\n";
  io::MiddleburyCalib c = io::parse_middlebury_calib(mb2014, "mb.txt");
  CHECK(c.focal == 3979.911);
  CHECK(c.cx == 1244.772);
  CHECK(c.cy == 1019.507);
  CHECK(c.baseline_mm == 193.001);
  CHECK(c.doffs == 124.343);
  CHECK(c.width == 2964);
  CHECK(c.height == 1988);
  CHECK(c.ndisp == 270);
  io::StereoCalibration g = io::stereo_calibration(c);
  CHECK(g.baseline == Approx(0.193001));
  CHECK(g.doffs == 124.343);
  // CRLF line ends, blank lines and spaces around '=' are fine; the optional keys may be absent.
  c = io::parse_middlebury_calib("\r\n cam0 = [700 0 150;0 700 125;0 0 1] \r\n\r\nbaseline = 160\r\n", "crlf.txt");
  CHECK(c.focal == 700);
  CHECK(c.cy == 125);
  CHECK(c.baseline_mm == 160);
  CHECK(!c.doffs);
  CHECK(!c.ndisp);
  CHECK(io::stereo_calibration(c).doffs == 0);
  const std::string cam = "cam0=[700 0 150; 0 700 125; 0 0 1]\n";
  const std::pair<std::string, std::string> bad[] = {
      {cam, "calibration 'x.txt': key 'baseline' is missing"},
      {"baseline=1\n", "key 'cam0' is missing"},
      {cam + "baseline=1\nbaseline=2\n", "key 'baseline' appears twice"},
      {cam + "baseline=1\n# a comment\n", "line 3 '# a comment' is not key=value"},
      {cam + "baseline=1\n=5\n", "line 3 '=5' is not key=value"},
      {cam + "baseline=inf\n", "key 'baseline' is not a number: 'inf'"},
      {cam + "baseline=nan\n", "key 'baseline' is not a number"},
      {cam + "baseline=0x10\n", "key 'baseline' is not a number"},
      {cam + "baseline=1e999\n", "key 'baseline' is not a number"},
      {cam + "baseline=++1\n", "key 'baseline' is not a number"},
      {cam + "baseline=-3\n", "key 'baseline' is not positive"},
      {cam + "baseline=1\nndisp=2.5\n", "key 'ndisp' is not a positive integer"},
      {cam + "baseline=1\nwidth=0\n", "key 'width' is not a positive integer"},
      {cam + "baseline=1\nheight=1e9\n", "key 'height' is not a positive integer"},
      {cam + "baseline=1\ndoffs=\n", "key 'doffs' is not a number"},
      {"cam0=[700 0 150; 0 700 125; 0 0 1; 0 0 1]\nbaseline=1\n", "key 'cam0' is not a 3x3 matrix"},
      {"cam0=[700 0 150 0; 0 700 125; 0 0]\nbaseline=1\n", "key 'cam0' is not a 3x3 matrix"},
      {"cam0=700 0 150; 0 700 125; 0 0 1\nbaseline=1\n", "key 'cam0' is not a 3x3 matrix"},
      {"cam0=[700 0 x; 0 700 125; 0 0 1]\nbaseline=1\n", "key 'cam0' has a non-number 'x'"},
      {"cam0=[-700 0 150; 0 700 125; 0 0 1]\nbaseline=1\n", "key 'cam0' focal length must be positive"},
      {cam + "baseline=1\n" + std::string(io::kMaxCalibBytes, ' '), "more than a calib.txt can be"},
  };
  for (const auto& [text, needle] : bad) {
    INFO(needle);
    test::expect_invalid([&] { io::parse_middlebury_calib(text, "x.txt"); }, needle);
  }
  // Control bytes and long values are quoted on one short line.
  try {
    io::parse_middlebury_calib(cam + "baseline=" + std::string(500, 'a') + "\r\x01\n", "x.txt");
    FAIL("accepted");
  } catch (const Error& e) {
    std::string what = e.what();
    CHECK(what.find('\n') == std::string::npos);
    CHECK(what.size() < 160);
  }
}

TEST_CASE("cli: --color, --confidence, --depth and --ply from one run", "[outputs]") {
  TempDir t;
  const double f = 500, b = 0.12;
  Result r = run_cli(infer_args(t / "d.npy", "--color '" + t / "c.png" + "' --confidence '" + t / "conf.npy" +
                                                  "' --depth '" + t / "z.pfm" + "' --ply '" + t / "p.ply" +
                                                  "' --focal 500 --baseline 0.12 --cx 100 --cy 80"));
  INFO(r.err);
  REQUIRE(r.code == 0);
  io::FloatArray disp = io::read_npy(t / "d.npy");
  REQUIRE(disp.shape == std::vector<int>{250, 300});

  cv::Mat color = cv::imread(t / "c.png", cv::IMREAD_UNCHANGED);
  REQUIRE(color.type() == CV_8UC3);
  CHECK(color.rows == 250);
  CHECK(color.cols == 300 + io::kColorBarWidth);
  cv::Mat bar = color(cv::Rect(300 + 6, 8, 16, 250 - 16));
  cv::Scalar sd, mean;
  cv::meanStdDev(bar.clone().reshape(1, bar.rows * bar.cols), mean, sd);
  CHECK(sd[0] > 30);  // a ramp, not a blank strip

  io::FloatArray conf = io::read_npy(t / "conf.npy");
  REQUIRE(conf.shape == disp.shape);
  for (float c : conf.data) {
    REQUIRE(c > 0);
    REQUIRE(c <= 1.0f + 1e-6f);
  }

  io::FloatArray z = io::read_pfm(t / "z.pfm");
  REQUIRE(z.shape == disp.shape);
  std::size_t finite = 0;
  for (std::size_t i = 0; i < z.data.size(); ++i) {
    if (std::isfinite(z.data[i]) && z.data[i] > 0) ++finite;
    if (disp.data[i] > 0) CHECK(z.data[i] == Approx(f * b / disp.data[i]).epsilon(1e-5));
  }
  for (int i : {0, 300 * 125 + 150, 300 * 249 + 299}) CHECK(z.data[i] == Approx(f * b / disp.data[i]).epsilon(1e-5));

  const std::string ply = slurp(t / "p.ply");
  const std::string end = "end_header\n";
  auto he = ply.find(end);
  REQUIRE(he != std::string::npos);
  const std::string header = ply.substr(0, he + end.size());
  CHECK(header.rfind("ply\nformat binary_little_endian 1.0\n", 0) == 0);
  CHECK(header.find("element vertex " + std::to_string(finite) + "\n") != std::string::npos);
  CHECK(header.find("property float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n") != std::string::npos);
  REQUIRE(ply.size() == header.size() + finite * 15);
  // The first point is pixel (0, 0) when its depth is valid: X = (0 - cx) Z / f, colour from the left image.
  if (disp.data[0] > 0) {
    float xyz[3];
    std::memcpy(xyz, ply.data() + header.size(), sizeof xyz);
    CHECK(xyz[2] == Approx(z.data[0]));
    CHECK(xyz[0] == Approx(-100 * z.data[0] / f));
    CHECK(xyz[1] == Approx(-80 * z.data[0] / f));
    cv::Vec3b bgr = cv::imread(kLeft, cv::IMREAD_COLOR).at<cv::Vec3b>(0, 0);
    const unsigned char* rgb = reinterpret_cast<const unsigned char*>(ply.data() + header.size() + 12);
    CHECK(int(rgb[0]) == bgr[2]);
    CHECK(int(rgb[2]) == bgr[0]);
  }
}

TEST_CASE("cli: --calib, ASCII PLY and a 16-bit confidence PNG", "[outputs]") {
  TempDir t;
  std::ofstream(t / "calib.txt") << "cam0=[700 0 150; 0 700 125; 0 0 1]\ndoffs=10\nbaseline=160\n";
  Result r = run_cli(infer_args(t / "d.pfm", "--calib '" + t / "calib.txt" + "' --ply '" + t / "p.ply" +
                                                 "' --ply-ascii --depth '" + t / "z.npy" + "' --confidence '" +
                                                 t / "conf.png" + "'"));
  INFO(r.err);
  REQUIRE(r.code == 0);
  io::FloatArray disp = io::read_pfm(t / "d.pfm"), z = io::read_npy(t / "z.npy");
  for (int i : {0, 300 * 125 + 150, 300 * 249 + 299})
    CHECK(z.data[i] == Approx(700 * 0.16 / (disp.data[i] + 10)).epsilon(1e-5));
  const std::string ply = slurp(t / "p.ply");
  CHECK(ply.rfind("ply\nformat ascii 1.0\n", 0) == 0);
  CHECK(ply.find("element vertex 75000\n") != std::string::npos);  // doffs 10 > 0: every depth is valid
  const std::string body = ply.substr(ply.find("end_header\n") + 11);
  CHECK(std::count(body.begin(), body.end(), '\n') == 75000);
  cv::Mat conf = cv::imread(t / "conf.png", cv::IMREAD_UNCHANGED);
  REQUIRE(conf.type() == CV_16U);
  CHECK(conf.size() == cv::Size(300, 250));
  double mn;
  cv::minMaxLoc(conf, &mn);
  CHECK(mn >= 65535.0 / 64 - 1);
}

TEST_CASE("cli: bad output flags fail before inference and leave no file", "[outputs]") {
  TempDir t;
  std::ofstream(t / "bad.txt") << "cam0=[700 0 150; 0 700]\nbaseline=160\n";
  std::ofstream(t / "good.txt") << "cam0=[700 0 150; 0 700 125; 0 0 1]\nbaseline=160\n";
  const std::string outs = "--confidence '" + t / "conf.pfm" + "' ";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"--ply '" + t / "p.ply" + "' --color '" + t / "c.png" + "'", "--ply needs --calib"},
      {"--ply '" + t / "p.ply" + "' --focal 500", "--ply needs --calib"},
      {"--depth '" + t / "z.pfm" + "' --baseline 0.1", "--depth needs --calib"},
      {"--ply '" + t / "p.ply" + "' --calib '" + t / "bad.txt" + "'", "cam0"},
      {"--ply '" + t / "p.ply" + "' --calib '" + t / "missing.txt" + "'", "cannot open calibration"},
      {"--ply '" + t / "p.ply" + "' --calib '" + t / "good.txt" + "' --focal 3", "not both"},
      {"--ply '" + t / "p.ply" + "' --focal -1 --baseline 0.1", "--focal must be positive"},
      {"--ply '" + t / "p.txt" + "' --focal 1 --baseline 0.1", "must end in .ply"},
      {"--color '" + t / "x.jpg" + "'", "must end in .png"},
      {"--depth '" + t / "z.png" + "' --focal 1 --baseline 1", "must end in .pfm, .npy"},
      {"--focal 500 --baseline 0.1", "need --depth or --ply"},
      {"--ply-ascii", "--ply-ascii needs --ply"},
      {"--ply '" + t / "p.ply" + "' --focal 1 --baseline 1 --cx inf", "finite"},
      {"--ply '" + t / "nofolder/p.ply" + "' --focal 1 --baseline 1", "does not exist"},
  };
  const std::size_t before = t.count();
  for (const auto& [flags, phrase] : cases) {
    Result r = run_cli(infer_args(t / "d.pfm", outs + flags));
    INFO("flags: " << flags << "\nstderr: " << r.err);
    CHECK(r.code == 3);  // bad input, not a crash
    CHECK(std::count(r.err.begin(), r.err.end(), '\n') == 1);
    CHECK(r.err.find(phrase) != std::string::npos);
    CHECK(t.count() == before);  // no output, no temporary
  }
}
