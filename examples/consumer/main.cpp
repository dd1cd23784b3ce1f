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
  psmnet::InferOptions options;  // max_disparity 192: a multiple of 16 for stackhourglass
  if (argc == 5) {
    char* end = nullptr;
    const long d = std::strtol(argv[4], &end, 10);
    if (*argv[4] == '\0' || *end != '\0' || d <= 0 || d > 4096) {
      std::fprintf(stderr, "MAX_DISPARITY must be a positive integer, not '%s'\n", argv[4]);
      return 2;
    }
    options.max_disparity = int(d);
  }
  // 8-bit BGR; cv::imread gives an empty Mat (it does not throw) for a missing or unreadable file.
  const cv::Mat left = cv::imread(argv[2], cv::IMREAD_COLOR);
  const cv::Mat right = cv::imread(argv[3], cv::IMREAD_COLOR);
  for (int i : {2, 3})
    if ((i == 2 ? left : right).empty()) {
      std::fprintf(stderr, "cannot read %s image '%s'\n", i == 2 ? "left" : "right", argv[i]);
      return 3;
    }
  try {
    psmnet::Model model(argv[1]);  // checkpoint *.tar; device "" = the first GPU, else the first CPU
    psmnet::InferResult r = model.infer_full(left, right, options);
    // r.disparity: CV_32F pixels; r.confidence: CV_32F peak softmax probability in (0, 1]
    std::printf("mean disparity %.6f\nmean confidence %.6f\n", cv::mean(r.disparity)[0], cv::mean(r.confidence)[0]);
  } catch (const psmnet::Error& e) {
    // e.code(): InvalidArgument, Io, BadImage, BadCheckpoint, Device or OpenCL
    std::fprintf(stderr, "%s error: %s\n", psmnet::to_string(e.code()), e.what());
    return psmnet::exit_code(e.code());  // 3, 4 or 5, as psmnet-cl exits for the same error
  }
  return 0;
}
