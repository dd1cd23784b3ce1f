// Derived outputs of a disparity map: a colour picture with a scale bar, a float map in any of the
// disparity formats, metric depth and a coloured point cloud (PLY). Everything is written through
// write_file_atomic: a failure never leaves a partial file.
#pragma once
#include <optional>
#include <string>

#include <opencv2/core.hpp>

#include "io/calib.hpp"

namespace psmnet::io {

// Pinhole stereo geometry of a rectified pair, in pixels and metres.
struct StereoCalibration {
  double focal = 0;     // f, pixels
  double cx = 0, cy = 0;  // principal point of the left camera, pixels
  double baseline = 0;  // B, metres
  double doffs = 0;     // x-difference of the principal points (Middlebury), pixels: Z = f * B / (d + doffs)
};

// Middlebury calib.txt through io::read_middlebury_calib_file (io/calib.hpp: the format, its checks and
// errors), as geometry: cam0's f, cx, cy, the baseline turned from millimetres into metres, doffs (0 when
// the file has none). Error(Io) when unreadable, Error(InvalidArgument) naming the file and the key.
StereoCalibration stereo_calibration(const MiddleburyCalib& calib);
StereoCalibration read_middlebury_calib(const std::string& path);

// Why calib gives no finite geometry for a width x height image whose disparities lie in
// 0..max_disparity, or nothing when it does. Finite geometry: focal and baseline positive normal numbers,
// d + doffs > 0 for the largest disparity, the depth there (the nearest a point can be) a positive normal
// float, and X, Y of every pixel at that depth finite floats. key: "focal", "baseline", "cx", "cy" or
// "doffs", the value to blame; why: a phrase with the numbers and units ("gives ...").
struct GeometryProblem {
  std::string key, why;
};
std::optional<GeometryProblem> geometry_problem(const StereoCalibration& calib, int width, int height,
                                                int max_disparity);

// Colour-coded disparity: COLORMAP_TURBO on the fixed scale 0..max_disparity (values outside are
// clamped), with a colour bar and tick labels to the right of the image. CV_8UC3 BGR, the image's height
// (at least kMinColorHeight) and the image's width + kColorBarWidth columns.
constexpr int kColorBarWidth = 80;
constexpr int kMinColorHeight = 120;
cv::Mat colorize_disparity(const cv::Mat& disparity, double max_disparity);

// Extension of path, lower case, with the dot (".png").
std::string lower_extension(const std::string& path);

// A CV_32F map as .pfm, .npy, or .png: 16-bit, value * png_scale rounded and saturated to 0..65535.
// Other extensions: Error(InvalidArgument).
void write_float_map(const std::string& path, const cv::Mat& map, double png_scale);

// Metric depth Z = f * B / (d + doffs), CV_32F; +inf where d + doffs <= 0 or d is not finite.
cv::Mat depth_from_disparity(const cv::Mat& disparity, const StereoCalibration& calib);

// Points X = (x - cx) Z / f, Y = (y - cy) Z / f, Z for every pixel with a finite Z > 0 (and finite X,
// Y: a disparity near 0 can put a point beyond float even with a sane calibration), coloured from
// left_bgr (CV_8UC3, the depth's size). Binary little-endian or ASCII PLY with float x y z and uchar
// red green blue. Returns the number of points written.
std::size_t write_ply(const std::string& path, const cv::Mat& depth, const cv::Mat& left_bgr,
                      const StereoCalibration& calib, bool binary = true);

}  // namespace psmnet::io
