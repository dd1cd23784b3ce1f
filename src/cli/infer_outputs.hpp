// The infer subcommand's extra outputs (--color, --confidence, --depth, --ply) and their geometry flags:
// registered on the CLI11 subcommand, validated completely before any inference (so a bad flag leaves
// no file behind), then written after it.
#pragma once
#include <CLI/CLI.hpp>
#include <opencv2/core.hpp>
#include <string>

#include "io/outputs.hpp"

namespace psmnet::cli {

struct InferOutputs {
  std::string color, confidence, depth, ply, calib;
  bool ply_ascii = false;
  double focal = 0, baseline = 0, cx = -1, cy = -1, doffs = 0;
  CLI::Option *focal_opt = nullptr, *baseline_opt = nullptr, *cx_opt = nullptr, *cy_opt = nullptr,
              *doffs_opt = nullptr;

  io::StereoCalibration geometry;  // set by validate() when depth or ply is asked for

  void add_options(CLI::App& infer);
  bool wants_confidence() const { return !confidence.empty(); }
  bool wants_any() const { return !color.empty() || !confidence.empty() || !depth.empty() || !ply.empty(); }
  // Throws psmnet::Error(InvalidArgument / Io) with a one-line reason. Reads --calib.
  void validate();
  // Image size known: fills the default principal point (the image centre) when not given, then refuses
  // (Error(InvalidArgument) naming the flag or the calib.txt key) a geometry with no finite depth or
  // point for this image and disparities 0..max_disparity (io::geometry_problem).
  void set_image_size(int width, int height, int max_disparity);
  void write(const cv::Mat& left_bgr, const cv::Mat& disparity, const cv::Mat& confidence_map, int max_disparity) const;
};

}  // namespace psmnet::cli
