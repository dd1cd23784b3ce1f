// psmnet::StereoPSMNet: a thin cv::StereoMatcher over Model::infer (see include/psmnet/stereo_matcher.hpp).
#include "psmnet/stereo_matcher.hpp"

#include <opencv2/imgproc.hpp>

namespace psmnet {

struct StereoPSMNet::Impl {
  Model model;
  InferOptions options;
  int disparity_type = CV_16S;
  // The StereoMatcher parameters PSMNet has no use for, kept so getters return what was set.
  int min_disparity = 0, block_size = 0, speckle_window_size = 0, speckle_range = 0, disp12_max_diff = 0;

  Impl(const std::string& weights, const ModelOptions& model_options) : model(weights, model_options) {}
};

namespace {

// Grey images become three equal channels: the network was trained on colour.
cv::Mat to_three_channels(cv::InputArray image) {
  cv::Mat m = image.getMat();
  if (m.type() == CV_8UC1 || m.type() == CV_32FC1) {
    cv::Mat colour;
    cv::cvtColor(m, colour, cv::COLOR_GRAY2BGR);
    return colour;
  }
  return m;
}

}  // namespace

cv::Ptr<StereoPSMNet> StereoPSMNet::create(const std::string& weights, int numDisparities, bool alignCorners,
                                           const ModelOptions& options) {
  return cv::makePtr<StereoPSMNet>(weights, numDisparities, alignCorners, options);
}

StereoPSMNet::StereoPSMNet(const std::string& weights, int numDisparities, bool alignCorners,
                           const ModelOptions& options)
    : impl_(std::make_unique<Impl>(weights, options)) {
  impl_->options.max_disparity = numDisparities;
  impl_->options.align_corners = alignCorners;
}

StereoPSMNet::~StereoPSMNet() = default;

void StereoPSMNet::compute(cv::InputArray left, cv::InputArray right, cv::OutputArray disparity) {
  cv::Mat d = impl_->model.infer(to_three_channels(left), to_three_channels(right), impl_->options);
  if (impl_->disparity_type == CV_32F) {
    d.copyTo(disparity);
  } else {
    d.convertTo(disparity, CV_16S, double(cv::StereoMatcher::DISP_SCALE));  // rounds, saturates
  }
}

int StereoPSMNet::getNumDisparities() const { return impl_->options.max_disparity; }
void StereoPSMNet::setNumDisparities(int numDisparities) { impl_->options.max_disparity = numDisparities; }
int StereoPSMNet::getDisparityType() const { return impl_->disparity_type; }
void StereoPSMNet::setDisparityType(int type) {
  if (type != CV_16S && type != CV_32F)
    throw Error(ErrorCode::InvalidArgument, "StereoPSMNet disparity type must be CV_16S or CV_32F, got " +
                                                cv::typeToString(type));
  impl_->disparity_type = type;
}
bool StereoPSMNet::getAlignCorners() const { return impl_->options.align_corners; }
void StereoPSMNet::setAlignCorners(bool alignCorners) { impl_->options.align_corners = alignCorners; }
Model& StereoPSMNet::model() { return impl_->model; }

int StereoPSMNet::getMinDisparity() const { return impl_->min_disparity; }
void StereoPSMNet::setMinDisparity(int minDisparity) { impl_->min_disparity = minDisparity; }
int StereoPSMNet::getBlockSize() const { return impl_->block_size; }
void StereoPSMNet::setBlockSize(int blockSize) { impl_->block_size = blockSize; }
int StereoPSMNet::getSpeckleWindowSize() const { return impl_->speckle_window_size; }
void StereoPSMNet::setSpeckleWindowSize(int speckleWindowSize) { impl_->speckle_window_size = speckleWindowSize; }
int StereoPSMNet::getSpeckleRange() const { return impl_->speckle_range; }
void StereoPSMNet::setSpeckleRange(int speckleRange) { impl_->speckle_range = speckleRange; }
int StereoPSMNet::getDisp12MaxDiff() const { return impl_->disp12_max_diff; }
void StereoPSMNet::setDisp12MaxDiff(int disp12MaxDiff) { impl_->disp12_max_diff = disp12MaxDiff; }

cv::String StereoPSMNet::getDefaultName() const { return "psmnet.StereoPSMNet"; }

}  // namespace psmnet
