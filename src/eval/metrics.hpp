// Disparity error metrics over the valid ground-truth pixels (finite and > 0):
//   EPE    mean |d - gt|
//   D1     KITTI's outlier rate: |d - gt| > 3 px and > 5 % of gt (a fraction, not a percentage)
//   bad-t  fraction with |d - gt| > t px, t = 1, 2, 3
// Summaries pool the pixels of all images (as KITTI's devkit does), so large images weigh more.
#pragma once
#include <cstddef>

#include <opencv2/core.hpp>

namespace psmnet::eval {

struct Metrics {
  double epe = 0, d1 = 0, bad1 = 0, bad2 = 0, bad3 = 0;  // NaN when count == 0
  std::size_t count = 0;                                  // valid GT pixels
};

// Sums that add across images; finish() turns them into Metrics.
struct MetricsAccumulator {
  double abs_sum = 0;
  std::size_t count = 0, d1 = 0, bad1 = 0, bad2 = 0, bad3 = 0;

  // disp and gt: CV_32F of the same size; throws Error(InvalidArgument) otherwise.
  void add(const cv::Mat& disp, const cv::Mat& gt);
  void add(const MetricsAccumulator& other);
  Metrics finish() const;
};

Metrics compute_metrics(const cv::Mat& disp, const cv::Mat& gt);

}  // namespace psmnet::eval
