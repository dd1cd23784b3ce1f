// Stereo benchmark layouts as published: which files make one sample, and reading their ground truth.
//
//   KITTI 2015   training/image_2/*_10.png, image_3/, disp_occ_0/, disp_noc_0/  (uint16 PNG, d = v / 256, 0 = invalid)
//   KITTI 2012   training/colored_0/*_10.png, colored_1/, disp_occ/, disp_noc/    (same encoding)
//   Middlebury   <scene>/im0.png, im1.png, disp0GT.pfm (disp0.pfm in the 2014 full-size release; inf = invalid),
//                optional mask0nocc.png (255 = non-occluded), calib.txt
//   Scene Flow   frames_cleanpass/<path>/left/*.png, .../right/, disparity/<path>/left/*.pfm
//
// Ground truth comes back as CV_32F with every invalid pixel set to 0 (metrics use finite and > 0).
#pragma once
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace psmnet::eval {

enum class Dataset { Kitti2015, Kitti2012, SceneFlow, Middlebury };

// "kitti2015" | "kitti2012" | "sceneflow" | "middlebury"; throws Error(InvalidArgument) otherwise.
Dataset parse_dataset(const std::string& name);
const char* dataset_name(Dataset d);

// Middlebury calib.txt (cam0=[f 0 cx; 0 f cy; 0 0 1], doffs, baseline in mm, width, height, ndisp), read by
// io::read_middlebury_calib_file (io/calib.hpp), with every one of these keys required here.
struct MiddleburyCalib {
  double focal = 0, cx = 0, cy = 0, doffs = 0, baseline = 0;
  int width = 0, height = 0, ndisp = 0;
};
// Throws Error(InvalidArgument) naming the file and the key when a key is missing or malformed.
MiddleburyCalib read_middlebury_calib(const std::string& path);

struct Sample {
  std::string name;                 // unique within the dataset, e.g. "000000_10", "Motorcycle", "TRAIN/A/0000/0006"
  std::string left, right, gt;      // paths (they may not exist: see missing)
  std::string gt_noc;               // KITTI non-occluded GT, or Middlebury mask0nocc.png; "" when none
  bool noc_is_mask = false;         // gt_noc is a Middlebury mask (255 = non-occluded), not a disparity
  std::optional<MiddleburyCalib> calib;
  std::vector<std::string> missing;  // "right image 'path'" etc.: such a sample is reported and skipped
  std::string unusable;              // why it cannot be evaluated (a bad calib.txt); "" when fine: also skipped
};

// Every sample under root in name order. root may be the dataset folder or its "training" folder (KITTI).
// Throws Error(Io) when root is not a folder of that layout. A Middlebury scene whose calib.txt cannot be
// read keeps read_middlebury_calib's message in `unusable`, so one bad scene is skipped, not the run.
std::vector<Sample> list_samples(Dataset dataset, const std::string& root);

struct GroundTruth {
  cv::Mat all;  // CV_32F, 0 where invalid
  cv::Mat noc;  // CV_32F, 0 where invalid or occluded; empty when the sample has no non-occluded GT
};
// Throws Error(Io / BadImage / InvalidArgument) naming the file when it cannot be read.
GroundTruth load_ground_truth(Dataset dataset, const Sample& sample);

// A KITTI disparity PNG (uint16, d = v / 256, 0 = invalid) as CV_32F.
cv::Mat read_kitti_disparity(const std::string& path);

}  // namespace psmnet::eval
