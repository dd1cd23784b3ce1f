// Loads a PSMNet checkpoint, infers the disparity of one stereo pair and prints its mean.
//   psmnet_consumer CHECKPOINT LEFT RIGHT [MAX_DISPARITY]
#include <cstdio>
#include <cstdlib>
#include <opencv2/imgcodecs.hpp>
#include <psmnet/psmnet.hpp>

int main(int argc, char** argv) {
  if (argc < 4 || argc > 5) {
    std::fprintf(stderr, "usage: %s CHECKPOINT LEFT RIGHT [MAX_DISPARITY]\n", argv[0]);
    return 2;
  }
  try {
    psmnet::Model model(argv[1]);
    cv::Mat left = cv::imread(argv[2], cv::IMREAD_COLOR), right = cv::imread(argv[3], cv::IMREAD_COLOR);
    if (left.empty() || right.empty()) {
      std::fprintf(stderr, "cannot read the images\n");
      return 3;
    }
    psmnet::InferOptions options;
    if (argc == 5) options.max_disparity = std::atoi(argv[4]);
    psmnet::InferResult r = model.infer_full(left, right, options);
    std::printf("mean disparity %.6f\nmean confidence %.6f\n", cv::mean(r.disparity)[0], cv::mean(r.confidence)[0]);
  } catch (const psmnet::Error& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
  return 0;
}
