#include "cli/infer_outputs.hpp"

#include <cmath>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <vector>

#include "io/array_io.hpp"
#include "psmnet/error.hpp"

namespace fs = std::filesystem;

namespace psmnet::cli {

namespace {

void check_path(const std::string& flag, const std::string& path, const std::vector<std::string>& exts) {
  if (path.empty()) return;
  const std::string ext = io::lower_extension(path);
  bool ok = false;
  std::string list;
  for (const auto& e : exts) ok |= ext == e, list += (list.empty() ? "" : ", ") + e;
  if (!ok) throw Error(ErrorCode::InvalidArgument, flag + " '" + path + "' must end in " + list);
  fs::path dir = fs::path(path).parent_path();
  std::error_code ec;
  if (!dir.empty() && !fs::is_directory(dir, ec))
    throw Error(ErrorCode::Io, flag + " folder '" + dir.string() + "' does not exist");
}

}  // namespace

void InferOutputs::add_options(CLI::App& infer) {
  infer.add_option("--color", color, "Colour disparity picture (.png): turbo colormap, fixed scale 0..max-disparity, with a colour bar");
  infer.add_option("--confidence", confidence,
                   "Confidence (peak softmax probability, 0..1): .pfm / .npy (float32) or .png (uint16 = c * 65535)");
  infer.add_option("--depth", depth, "Depth in metres (.pfm / .npy float32; +inf where d + doffs <= 0); needs --calib or --focal/--baseline");
  infer.add_option("--ply", ply, "Point cloud (.ply, metres, coloured from the left image); needs --calib or --focal/--baseline");
  infer.add_flag("--ply-ascii", ply_ascii, "Write the PLY as ASCII instead of binary little endian");
  focal_opt = infer.add_option("--focal", focal, "Focal length f in pixels (for --depth / --ply)");
  baseline_opt = infer.add_option("--baseline", baseline, "Baseline B in metres (for --depth / --ply)");
  cx_opt = infer.add_option("--cx", cx, "Principal point x in pixels (default: image centre)");
  cy_opt = infer.add_option("--cy", cy, "Principal point y in pixels (default: image centre)");
  doffs_opt = infer.add_option("--doffs", doffs, "Disparity offset in pixels: Z = f * B / (d + doffs) (default 0)");
  infer.add_option("--calib", calib, "Middlebury calib.txt (cam0=[f 0 cx; 0 f cy; 0 0 1], doffs, baseline in mm)");
}

void InferOutputs::validate() {
  check_path("--color", color, {".png"});
  check_path("--confidence", confidence, {".pfm", ".npy", ".png"});
  check_path("--depth", depth, {".pfm", ".npy"});
  check_path("--ply", ply, {".ply"});
  if (ply_ascii && ply.empty()) throw Error(ErrorCode::InvalidArgument, "--ply-ascii needs --ply");
  const bool manual = focal_opt->count() || baseline_opt->count() || cx_opt->count() || cy_opt->count() || doffs_opt->count();
  const bool needs = !depth.empty() || !ply.empty();
  if (!needs) {
    if (manual || !calib.empty())
      throw Error(ErrorCode::InvalidArgument, "--calib / --focal / --baseline / --cx / --cy / --doffs need --depth or --ply");
    return;
  }
  if (!calib.empty()) {
    if (manual) throw Error(ErrorCode::InvalidArgument, "give either --calib or --focal/--baseline [--cx --cy --doffs], not both");
    geometry = io::read_middlebury_calib(calib);
    return;
  }
  if (!focal_opt->count() || !baseline_opt->count())
    throw Error(ErrorCode::InvalidArgument, std::string(!ply.empty() ? "--ply" : "--depth") +
                                                " needs --calib FILE or both --focal F (pixels) and --baseline B (metres)");
  if (!(focal > 0)) throw Error(ErrorCode::InvalidArgument, "--focal must be positive");
  if (!(baseline > 0)) throw Error(ErrorCode::InvalidArgument, "--baseline must be positive");
  if (!std::isfinite(focal) || !std::isfinite(baseline) || !std::isfinite(cx) || !std::isfinite(cy) || !std::isfinite(doffs))
    throw Error(ErrorCode::InvalidArgument, "--focal, --baseline, --cx, --cy and --doffs must be finite numbers");
  geometry.focal = focal, geometry.baseline = baseline, geometry.doffs = doffs;
  geometry.cx = cx, geometry.cy = cy;
}

void InferOutputs::set_image_size(int width, int height, int max_disparity) {
  if (depth.empty() && ply.empty()) return;
  if (calib.empty()) {
    if (!cx_opt->count()) geometry.cx = (width - 1) / 2.0;
    if (!cy_opt->count()) geometry.cy = (height - 1) / 2.0;
  }
  const auto problem = io::geometry_problem(geometry, width, height, max_disparity);
  if (!problem) return;
  if (calib.empty()) throw Error(ErrorCode::InvalidArgument, "--" + problem->key + " " + problem->why);
  // In calib.txt, f, cx and cy are entries of cam0; the baseline there is in millimetres.
  const bool in_cam0 = problem->key == "focal" || problem->key == "cx" || problem->key == "cy";
  io::throw_calib_error(calib, in_cam0 ? "cam0" : problem->key,
                        (in_cam0 ? "(" + std::string(problem->key == "focal" ? "f" : problem->key) + ") " : "") +
                            problem->why + (problem->key == "baseline" ? " (after mm -> m)" : ""));
}

void InferOutputs::write(const cv::Mat& left_bgr, const cv::Mat& disparity, const cv::Mat& confidence_map,
                         int max_disparity) const {
  if (!color.empty()) {
    std::vector<uchar> png;
    if (!cv::imencode(".png", io::colorize_disparity(disparity, max_disparity), png))
      throw Error(ErrorCode::Io, "cannot encode '" + color + "' as PNG");
    io::write_file_atomic(color, std::string(png.begin(), png.end()));
  }
  if (!confidence.empty()) io::write_float_map(confidence, confidence_map, 65535.0);
  if (!depth.empty() || !ply.empty()) {
    cv::Mat z = io::depth_from_disparity(disparity, geometry);
    if (!depth.empty()) io::write_float_map(depth, z, 1.0);
    if (!ply.empty()) io::write_ply(ply, z, left_bgr, geometry, !ply_ascii);
  }
}

}  // namespace psmnet::cli
