// psmnet::StereoPSMNet: PSMNet behind OpenCV's cv::StereoMatcher interface, so a pipeline written for
// cv::StereoSGBM / cv::StereoBM swaps matchers in one line:
//   cv::Ptr<cv::StereoMatcher> m = psmnet::StereoPSMNet::create("ckpt.tar", 192);  // was StereoSGBM::create(0, 192, 5)
//   m->compute(left, right, disparity);  // CV_16S, disparity x 16, as StereoSGBM gives it
//
// Output type (setDisparityType): CV_16S (the default, fixed point with StereoMatcher::DISP_SHIFT = 4
// fractional bits, i.e. round(d * 16), like StereoSGBM) or CV_32F (disparity in pixels, as Model::infer).
// PSMNet gives every pixel a disparity, so there are no "invalid" values.
// Input: CV_8UC3 BGR or CV_32FC3 RGB in [0, 1] as Model::infer takes them; CV_8UC1 / CV_32FC1 grey is
// replicated to three channels first; both images of one type (grey with colour is refused, as Model
// refuses mixed types). Anything else, an empty Mat included, throws psmnet::Error(InvalidArgument): every
// failure of this class is a psmnet::Error, OpenCV's own exceptions included.
// numDisparities is the model's max disparity (a positive multiple of 4, of 16 for stackhourglass, at most
// 1024), checked by create and setNumDisparities (Error(InvalidArgument)). minDisparity,
// blockSize, speckleWindowSize, speckleRange and disp12MaxDiff have no meaning for PSMNet: their setters
// store the value (getters return it) and nothing else changes.
// Thread safety as Model: one StereoPSMNet per thread at a time.
#pragma once
#include <memory>
#include <string>

#include <opencv2/calib3d.hpp>

#include "psmnet/psmnet.hpp"

namespace psmnet {

class StereoPSMNet final : public cv::StereoMatcher {
 public:
  // Checks numDisparities and loads the checkpoint now (see Model's constructor); errors are psmnet::Error.
  static cv::Ptr<StereoPSMNet> create(const std::string& weights, int numDisparities = 192,
                                      bool alignCorners = false, const ModelOptions& options = {});
  StereoPSMNet(const std::string& weights, int numDisparities, bool alignCorners, const ModelOptions& options);
  ~StereoPSMNet() override;

  void compute(cv::InputArray left, cv::InputArray right, cv::OutputArray disparity) override;

  int getNumDisparities() const override;
  void setNumDisparities(int numDisparities) override;
  // CV_16S (default) or CV_32F; another type throws Error(InvalidArgument).
  int getDisparityType() const;
  void setDisparityType(int type);
  bool getAlignCorners() const;
  void setAlignCorners(bool alignCorners);
  // A device memory budget in bytes (0: none), as InferOptions::max_memory_bytes: above it the 3D part runs
  // exactly in bands of rows.
  std::size_t getMaxMemory() const;
  void setMaxMemory(std::size_t bytes);
  Model& model();  // the underlying Model (e.g. for infer_full's confidence)

  // Kept for the StereoMatcher interface only: stored, returned, otherwise unused.
  int getMinDisparity() const override;
  void setMinDisparity(int minDisparity) override;
  int getBlockSize() const override;
  void setBlockSize(int blockSize) override;
  int getSpeckleWindowSize() const override;
  void setSpeckleWindowSize(int speckleWindowSize) override;
  int getSpeckleRange() const override;
  void setSpeckleRange(int speckleRange) override;
  int getDisp12MaxDiff() const override;
  void setDisp12MaxDiff(int disp12MaxDiff) override;

  cv::String getDefaultName() const override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace psmnet
