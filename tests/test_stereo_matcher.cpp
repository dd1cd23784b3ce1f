// psmnet::StereoPSMNet (cv::StereoMatcher): CV_32F and CV_16S (x16, as StereoSGBM) outputs against
// Model::infer on the same pair and against the reference disparity; grey input; the setters.
#include <catch2/catch.hpp>
#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "io/array_io.hpp"
#include "psmnet/stereo_matcher.hpp"

using namespace psmnet;

namespace {

const std::string kData = PSMNET_TEST_DATA;
const std::string kCheckpoint = kData + "/psmnet_stackhourglass_seed1.tar";

struct Stats {
  double max_abs = 0, mean_abs = 0;
};

// |a * scale - b| over every pixel, a of any depth, b CV_32F.
Stats diff(const cv::Mat& a, double scale, const cv::Mat& b) {
  REQUIRE(a.size() == b.size());
  cv::Mat a32;
  a.convertTo(a32, CV_64F, scale);
  Stats s;
  for (int y = 0; y < b.rows; ++y)
    for (int x = 0; x < b.cols; ++x) {
      const double d = std::abs(a32.at<double>(y, x) - b.at<float>(y, x));
      s.max_abs = std::max(s.max_abs, d);
      s.mean_abs += d;
    }
  s.mean_abs /= double(b.total());
  return s;
}

cv::Mat reference_disparity() {
  io::FloatArray want = io::read_npy(kData + "/sh_small_disp.npy");
  REQUIRE(want.shape.size() == 2);
  return cv::Mat(want.shape[0], want.shape[1], CV_32F, want.data.data()).clone();
}

}  // namespace

TEST_CASE("StereoPSMNet: CV_16S x16 and CV_32F equal Model::infer and the reference", "[stereo_matcher]") {
  const cv::Mat left = cv::imread(kData + "/crop_left.png", cv::IMREAD_COLOR);
  const cv::Mat right = cv::imread(kData + "/crop_right.png", cv::IMREAD_COLOR);
  REQUIRE(!left.empty());
  InferOptions options;
  options.max_disparity = 64;
  const cv::Mat model_disparity = Model(kCheckpoint).infer(left, right, options);
  const cv::Mat reference = reference_disparity();

  cv::Ptr<StereoPSMNet> psm = StereoPSMNet::create(kCheckpoint, 64);
  cv::Ptr<cv::StereoMatcher> matcher = psm;  // used as any OpenCV matcher
  CHECK(matcher->getNumDisparities() == 64);
  CHECK(psm->getDisparityType() == CV_16S);

  cv::Mat fixed;
  matcher->compute(left, right, fixed);
  REQUIRE(fixed.type() == CV_16SC1);
  // round(d * 16): within half a step of the Model's disparity, and of the reference (+ its tolerance).
  const double step = 1.0 / cv::StereoMatcher::DISP_SCALE;
  Stats m16 = diff(fixed, step, model_disparity);
  INFO("CV_16S vs Model: max " << m16.max_abs << ", mean " << m16.mean_abs);
  CHECK(m16.max_abs <= step / 2 + 1e-6);
  Stats r16 = diff(fixed, step, reference);
  CHECK(r16.max_abs <= step / 2 + 2e-2);

  psm->setDisparityType(CV_32F);
  cv::Mat disparity;
  matcher->compute(left, right, disparity);
  REQUIRE(disparity.type() == CV_32FC1);
  Stats m32 = diff(disparity, 1.0, model_disparity);
  INFO("CV_32F vs Model: max " << m32.max_abs);
  CHECK(m32.max_abs <= 1e-5);
  Stats r32 = diff(disparity, 1.0, reference);
  INFO("CV_32F vs reference: max " << r32.max_abs << ", mean " << r32.mean_abs);
  CHECK(r32.mean_abs <= 1e-3);
  CHECK(r32.max_abs <= 2e-2);

  // Grey input is replicated to three channels: the same as giving the grey image as BGR.
  cv::Mat grey_left, grey_right, grey_bgr_left, grey_bgr_right;
  cv::cvtColor(left, grey_left, cv::COLOR_BGR2GRAY);
  cv::cvtColor(right, grey_right, cv::COLOR_BGR2GRAY);
  cv::merge(std::vector<cv::Mat>{grey_left, grey_left, grey_left}, grey_bgr_left);
  cv::merge(std::vector<cv::Mat>{grey_right, grey_right, grey_right}, grey_bgr_right);
  const cv::Mat grey_model = Model(kCheckpoint).infer(grey_bgr_left, grey_bgr_right, options);
  cv::Mat grey;
  matcher->compute(grey_left, grey_right, grey);
  CHECK(diff(grey, 1.0, grey_model).max_abs <= 1e-5);
}

TEST_CASE("StereoPSMNet: setters without meaning keep their value, bad options throw", "[stereo_matcher]") {
  cv::Ptr<StereoPSMNet> m = StereoPSMNet::create(kCheckpoint);
  CHECK(m->getNumDisparities() == 192);
  CHECK_FALSE(m->getAlignCorners());
  m->setMinDisparity(-3);
  m->setBlockSize(5);
  m->setSpeckleWindowSize(100);
  m->setSpeckleRange(2);
  m->setDisp12MaxDiff(1);
  m->setNumDisparities(96);
  m->setAlignCorners(true);
  CHECK(m->getMinDisparity() == -3);
  CHECK(m->getBlockSize() == 5);
  CHECK(m->getSpeckleWindowSize() == 100);
  CHECK(m->getSpeckleRange() == 2);
  CHECK(m->getDisp12MaxDiff() == 1);
  CHECK(m->getNumDisparities() == 96);
  CHECK(m->getAlignCorners());
  CHECK(m->getDefaultName() == "psmnet.StereoPSMNet");

  try {
    m->setDisparityType(CV_8U);
    FAIL("CV_8U accepted");
  } catch (const Error& e) {
    CHECK(e.code() == ErrorCode::InvalidArgument);
    CHECK(std::string(e.what()).find("CV_16S or CV_32F") != std::string::npos);
  }
  CHECK(m->getDisparityType() == CV_16S);

  const cv::Mat left = cv::imread(kData + "/crop_left.png", cv::IMREAD_COLOR);
  // Not a multiple of 4, nor of 16 for this stackhourglass checkpoint: refused when set, the old value kept.
  CHECK_THROWS_WITH(m->setNumDisparities(30), Catch::Contains("positive multiple of 4, got 30"));
  CHECK_THROWS_WITH(m->setNumDisparities(40), Catch::Contains("multiple of 16 for the stackhourglass model, got 40"));
  CHECK(m->getNumDisparities() == 96);
  cv::Mat out;
  cv::Mat four_channels(left.size(), CV_8UC4, cv::Scalar::all(0));
  m->setNumDisparities(64);
  CHECK_THROWS_WITH(m->compute(four_channels, four_channels, out), Catch::Contains("left image is CV_8UC4"));
  CHECK_THROWS_AS(StereoPSMNet::create(kData + "/no_such_checkpoint.tar"), Error);
}

// Every failure is a psmnet::Error (the shipped example catches only that): an empty Mat used to be
// cvtColor's cv::Exception; numDisparities is checked at create; grey beside colour is refused as Model
// refuses mixed types, not converted silently.
TEST_CASE("StereoPSMNet: empty, mixed grey/colour and bad numDisparities are psmnet::Error at once", "[stereo_matcher]") {
  auto expect_invalid = [](auto f, const std::string& phrase) {
    try {
      f();
      FAIL("accepted: " << phrase);
    } catch (const Error& e) {
      CHECK(e.code() == ErrorCode::InvalidArgument);
      CHECK_THAT(e.what(), Catch::Contains(phrase));
    } catch (const std::exception& e) {
      FAIL("not a psmnet::Error: " << e.what());
    }
  };
  expect_invalid([] { StereoPSMNet::create(kCheckpoint, 0); }, "max disparity must be a positive multiple of 4, got 0");
  expect_invalid([] { StereoPSMNet::create(kCheckpoint, -4); }, "positive multiple of 4, got -4");
  expect_invalid([] { StereoPSMNet::create(kCheckpoint, 40); }, "multiple of 16 for the stackhourglass model, got 40");
  expect_invalid([] { StereoPSMNet::create(kCheckpoint, 2048); }, "above the supported 1024");
  cv::Ptr<StereoPSMNet> m = StereoPSMNet::create(kCheckpoint, 64);
  const cv::Mat left = cv::imread(kData + "/crop_left.png", cv::IMREAD_COLOR);
  cv::Mat grey, out;
  cv::cvtColor(left, grey, cv::COLOR_BGR2GRAY);
  expect_invalid([&] { m->compute(cv::Mat(), cv::Mat(), out); }, "left image is empty");
  expect_invalid([&] { m->compute(left, cv::Mat(), out); }, "right image is empty");
  expect_invalid([&] { m->compute(grey, left, out); }, "left and right images differ in type (CV_8UC1 and CV_8UC3)");
  expect_invalid([&] { m->compute(left, grey, out); }, "differ in type (CV_8UC3 and CV_8UC1)");
  CHECK(out.empty());
}
