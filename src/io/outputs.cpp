#include "io/outputs.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <tuple>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "io/array_io.hpp"
#include "io/calib.hpp"
#include "psmnet/error.hpp"

namespace psmnet::io {

StereoCalibration stereo_calibration(const MiddleburyCalib& m) {
  StereoCalibration c;
  c.focal = m.focal, c.cx = m.cx, c.cy = m.cy;
  c.baseline = m.baseline_mm / 1000.0;  // mm -> m
  c.doffs = m.doffs.value_or(0.0);
  return c;
}

StereoCalibration read_middlebury_calib(const std::string& path) {
  return stereo_calibration(read_middlebury_calib_file(path));
}

std::optional<GeometryProblem> geometry_problem(const StereoCalibration& c, int width, int height,
                                                int max_disparity) {
  auto num = [](double v) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.6g", v);
    return std::string(buf);
  };
  const std::pair<const char*, double> values[] = {
      {"focal", c.focal}, {"baseline", c.baseline}, {"cx", c.cx}, {"cy", c.cy}, {"doffs", c.doffs}};
  for (const auto& [key, v] : values)
    if (!std::isfinite(v)) return GeometryProblem{key, "is not a finite number"};
  if (!(c.focal > 0) || !std::isnormal(c.focal))
    return GeometryProblem{"focal", "must be a positive number of pixels, not " + num(c.focal)};
  if (!(c.baseline > 0) || !std::isnormal(c.baseline))
    return GeometryProblem{"baseline", "must be a positive number of metres, not " + num(c.baseline)};
  if (max_disparity < 1 || width < 1 || height < 1) return std::nullopt;  // refused elsewhere
  const double d_near = double(max_disparity) + c.doffs;
  if (!(d_near > 0))
    return GeometryProblem{"doffs", "= " + num(c.doffs) + " px makes d + doffs <= 0 for every disparity 0.." +
                                        std::to_string(max_disparity) + ": every depth would be +inf"};
  const double z_near = c.focal * c.baseline / d_near;
  if (!(z_near >= std::numeric_limits<float>::min() && z_near <= std::numeric_limits<float>::max()))
    return GeometryProblem{"focal", "= " + num(c.focal) + " px with baseline " + num(c.baseline) +
                                        " m gives depths (" + num(z_near) + " m at d = " +
                                        std::to_string(max_disparity) + ") that float cannot hold"};
  // X = (x - cx) Z / f = (x - cx) B / (d + doffs) at the nearest depth; farther points are farther out.
  const double along_x = std::max(std::fabs(c.cx), std::fabs(double(width - 1) - c.cx));
  const double along_y = std::max(std::fabs(c.cy), std::fabs(double(height - 1) - c.cy));
  const double float_max = std::numeric_limits<float>::max();
  for (const auto& [key, along, v] : {std::tuple{"cx", along_x, c.cx}, std::tuple{"cy", along_y, c.cy}}) {
    const double reach = along * c.baseline / d_near;
    if (!(reach <= float_max))
      return GeometryProblem{key, "= " + num(v) + " px puts the points of this " + std::to_string(width) + "x" +
                                      std::to_string(height) + " image at " + num(reach) +
                                      " m from the axis, beyond float"};
  }
  return std::nullopt;
}

cv::Mat colorize_disparity(const cv::Mat& disparity, double max_disparity) {
  if (disparity.empty() || disparity.type() != CV_32F)
    throw Error(ErrorCode::InvalidArgument, "colorize_disparity needs a non-empty CV_32F map");
  if (!(max_disparity > 0)) throw Error(ErrorCode::InvalidArgument, "colorize_disparity needs max_disparity > 0");
  cv::Mat u8;
  cv::Mat clean = disparity.clone();
  cv::patchNaNs(clean, 0.0);
  clean.convertTo(u8, CV_8U, 255.0 / max_disparity);  // saturates: fixed scale 0..max_disparity
  cv::Mat colored;
  cv::applyColorMap(u8, colored, cv::COLORMAP_TURBO);

  const int h = std::max(disparity.rows, kMinColorHeight), w = disparity.cols;
  cv::Mat out(h, w + kColorBarWidth, CV_8UC3, cv::Scalar(255, 255, 255));
  colored.copyTo(out(cv::Rect(0, 0, w, disparity.rows)));
  // Bar: 16 px wide, top = max_disparity, bottom = 0, with margins for the labels.
  const int margin = 8, bar_x = w + 6, bar_w = 16, top = margin, bottom = h - margin;
  cv::Mat ramp(bottom - top, 1, CV_8U);
  for (int i = 0; i < ramp.rows; ++i)
    ramp.at<uchar>(i) = cv::saturate_cast<uchar>(255.0 * (ramp.rows - 1 - i) / std::max(1, ramp.rows - 1));
  cv::Mat ramp_c;
  cv::applyColorMap(ramp, ramp_c, cv::COLORMAP_TURBO);
  cv::Mat bar;
  cv::resize(ramp_c, bar, cv::Size(bar_w, ramp.rows), 0, 0, cv::INTER_NEAREST);
  bar.copyTo(out(cv::Rect(bar_x, top, bar_w, ramp.rows)));
  cv::rectangle(out, cv::Rect(bar_x - 1, top - 1, bar_w + 2, ramp.rows + 2), cv::Scalar(0, 0, 0), 1);
  const int ticks = 4;
  for (int k = 0; k <= ticks; ++k) {
    const double value = max_disparity * k / ticks;
    const int y = bottom - 1 - int(std::lround(double(ramp.rows - 1) * k / ticks));
    cv::line(out, {bar_x + bar_w, y}, {bar_x + bar_w + 4, y}, cv::Scalar(0, 0, 0), 1);
    char label[32];
    std::snprintf(label, sizeof label, "%g", std::round(value * 10) / 10);
    cv::putText(out, label, {bar_x + bar_w + 7, y + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.35, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  return out;
}

std::string lower_extension(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char ch) { return char(std::tolower(ch)); });
  return ext;
}

void write_float_map(const std::string& path, const cv::Mat& map_in, double png_scale) {
  if (map_in.empty() || map_in.type() != CV_32F) throw Error(ErrorCode::InvalidArgument, "write_float_map needs a CV_32F map");
  cv::Mat map = map_in.isContinuous() ? map_in : map_in.clone();
  const std::string ext = lower_extension(path);
  if (ext == ".pfm") {
    write_pfm(path, map.rows, map.cols, map.ptr<float>());
  } else if (ext == ".npy") {
    FloatArray a;
    a.shape = {map.rows, map.cols};
    a.data.assign(map.ptr<float>(), map.ptr<float>() + map.total());
    write_npy(path, a);
  } else if (ext == ".png") {
    cv::Mat clean = map.clone(), u16;
    cv::patchNaNs(clean, 0.0);
    clean.convertTo(u16, CV_16U, png_scale);
    std::vector<uchar> png;
    if (!cv::imencode(".png", u16, png)) throw Error(ErrorCode::Io, "cannot encode '" + path + "' as PNG");
    write_file_atomic(path, std::string(png.begin(), png.end()));
  } else {
    throw Error(ErrorCode::InvalidArgument, "'" + path + "' must end in .pfm, .npy or .png");
  }
}

cv::Mat depth_from_disparity(const cv::Mat& disparity, const StereoCalibration& c) {
  if (disparity.empty() || disparity.type() != CV_32F)
    throw Error(ErrorCode::InvalidArgument, "depth_from_disparity needs a CV_32F map");
  cv::Mat z(disparity.size(), CV_32F);
  const double fb = c.focal * c.baseline;
  for (int y = 0; y < z.rows; ++y)
    for (int x = 0; x < z.cols; ++x) {
      const double d = double(disparity.at<float>(y, x)) + c.doffs;
      z.at<float>(y, x) = std::isfinite(d) && d > 0 ? float(fb / d) : std::numeric_limits<float>::infinity();
    }
  return z;
}

std::size_t write_ply(const std::string& path, const cv::Mat& depth, const cv::Mat& left_bgr,
                      const StereoCalibration& c, bool binary) {
  if (depth.type() != CV_32F || left_bgr.type() != CV_8UC3 || depth.size() != left_bgr.size())
    throw Error(ErrorCode::InvalidArgument, "write_ply needs CV_32F depth and a CV_8UC3 image of the same size");
  std::string body;
  std::ostringstream ascii;
  ascii.precision(9);
  std::size_t n = 0;
  for (int y = 0; y < depth.rows; ++y)
    for (int x = 0; x < depth.cols; ++x) {
      const float z = depth.at<float>(y, x);
      if (!std::isfinite(z) || !(z > 0)) continue;
      const float px = float((x - c.cx) * z / c.focal), py = float((y - c.cy) * z / c.focal);
      if (!std::isfinite(px) || !std::isfinite(py)) continue;
      const cv::Vec3b bgr = left_bgr.at<cv::Vec3b>(y, x);
      const unsigned char rgb[3] = {bgr[2], bgr[1], bgr[0]};
      if (binary) {
        // PLY binary_little_endian; x86/ARM hosts are little endian.
        const float xyz[3] = {px, py, z};
        body.append(reinterpret_cast<const char*>(xyz), sizeof xyz);
        body.append(reinterpret_cast<const char*>(rgb), 3);
      } else {
        ascii << px << ' ' << py << ' ' << z << ' ' << int(rgb[0]) << ' ' << int(rgb[1]) << ' ' << int(rgb[2]) << '\n';
      }
      ++n;
    }
  std::string header = std::string("ply\nformat ") + (binary ? "binary_little_endian" : "ascii") +
                       " 1.0\ncomment psmnet-cl point cloud, metres\nelement vertex " + std::to_string(n) +
                       "\nproperty float x\nproperty float y\nproperty float z\n"
                       "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";
  write_file_atomic(path, header + (binary ? body : ascii.str()));
  return n;
}

}  // namespace psmnet::io
