// An OpenCV stereo pipeline with PSMNet as its cv::StereoMatcher: the one line that made a StereoSGBM
// now makes a psmnet::StereoPSMNet; compute() gives CV_16S disparity x 16 as StereoSGBM does.
//   psmnet_stereo_matcher CHECKPOINT LEFT RIGHT [NUM_DISPARITIES]
#include <cstdio>
#include <cstdlib>
#include <opencv2/imgcodecs.hpp>
#include <psmnet/stereo_matcher.hpp>

int main(int argc, char** argv) {
  if (argc < 4 || argc > 5) {
    std::fprintf(stderr, "usage: %s CHECKPOINT LEFT RIGHT [NUM_DISPARITIES]\n", argv[0]);
    return 2;
  }
  const int num_disparities = argc >= 5 ? std::atoi(argv[4]) : 192;
  try {
    cv::Mat left = cv::imread(argv[2], cv::IMREAD_COLOR), right = cv::imread(argv[3], cv::IMREAD_COLOR);
    if (left.empty() || right.empty()) {
      std::fprintf(stderr, "cannot read the images\n");
      return 3;
    }
    // Was: cv::Ptr<cv::StereoMatcher> matcher = cv::StereoSGBM::create(0, num_disparities, 5);
    cv::Ptr<cv::StereoMatcher> matcher = psmnet::StereoPSMNet::create(argv[1], num_disparities);
    cv::Mat fixed_point;
    matcher->compute(left, right, fixed_point);  // CV_16S, disparity * 16
    cv::Mat disparity;
    fixed_point.convertTo(disparity, CV_32F, 1.0 / cv::StereoMatcher::DISP_SCALE);
    std::printf("mean disparity %.6f\n", cv::mean(disparity)[0]);
  } catch (const psmnet::Error& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
  return 0;
}
