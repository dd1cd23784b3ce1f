#include "eval/metrics.hpp"

#include <cmath>
#include <limits>
#include <string>

#include "psmnet/error.hpp"

namespace psmnet::eval {

void MetricsAccumulator::add(const cv::Mat& disp, const cv::Mat& gt) {
  if (disp.type() != CV_32F || gt.type() != CV_32F || disp.size() != gt.size())
    throw Error(ErrorCode::InvalidArgument,
                "metrics need two CV_32F maps of one size, got " + std::to_string(disp.cols) + "x" +
                    std::to_string(disp.rows) + " and " + std::to_string(gt.cols) + "x" + std::to_string(gt.rows));
  for (int y = 0; y < gt.rows; ++y) {
    const float* d = disp.ptr<float>(y);
    const float* g = gt.ptr<float>(y);
    for (int x = 0; x < gt.cols; ++x) {
      float t = g[x];
      if (!(std::isfinite(t) && t > 0.f)) continue;
      double e = std::fabs(double(d[x]) - double(t));
      if (std::isnan(e)) e = std::numeric_limits<double>::infinity();  // a NaN prediction counts as wrong
      abs_sum += e;
      ++count;
      bad1 += e > 1.0;
      bad2 += e > 2.0;
      bad3 += e > 3.0;
      d1 += e > 3.0 && e > 0.05 * double(t);
    }
  }
}

void MetricsAccumulator::add(const MetricsAccumulator& o) {
  abs_sum += o.abs_sum;
  count += o.count;
  d1 += o.d1;
  bad1 += o.bad1;
  bad2 += o.bad2;
  bad3 += o.bad3;
}

Metrics MetricsAccumulator::finish() const {
  Metrics m;
  m.count = count;
  if (count == 0) {
    m.epe = m.d1 = m.bad1 = m.bad2 = m.bad3 = std::numeric_limits<double>::quiet_NaN();
    return m;
  }
  double n = double(count);
  m.epe = abs_sum / n;
  m.d1 = double(d1) / n;
  m.bad1 = double(bad1) / n;
  m.bad2 = double(bad2) / n;
  m.bad3 = double(bad3) / n;
  return m;
}

Metrics compute_metrics(const cv::Mat& disp, const cv::Mat& gt) {
  MetricsAccumulator a;
  a.add(disp, gt);
  return a.finish();
}

}  // namespace psmnet::eval
