// psmnet::StereoPSMNet: a thin cv::StereoMatcher over Model::infer (see include/psmnet/stereo_matcher.hpp).
#include "psmnet/stereo_matcher.hpp"

#include <opencv2/imgproc.hpp>

#include "model/architecture.hpp"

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

[[noreturn]] void invalid(const std::string& m) { throw Error(ErrorCode::InvalidArgument, m); }

// The max disparity rules of the network (a positive multiple of 4, of 16 for stackhourglass, at most
// 1024), checked when they are set rather than at the first compute.
void check_disparities(Architecture a, int n) {
  model::GraphOptions o;
  o.height = o.width = 256;
  o.max_disparity = n;
  model::validate_size(a == Architecture::Auto ? Architecture::Basic : a, o);
}

// Grey images become three equal channels: the network was trained on colour. Both images must be of
// one type (Model::infer refuses a mixed pair; grey beside colour would be converted into one silently).
void to_three_channels(const cv::Mat& left, const cv::Mat& right, cv::Mat& l3, cv::Mat& r3) {
  for (const cv::Mat* m : {&left, &right})
    if (m->empty())
      invalid(std::string(m == &left ? "left" : "right") +
              " image is empty (cv::imread gives an empty Mat for a missing or unreadable file)");
  for (const cv::Mat* m : {&left, &right}) {
    const int t = m->type();
    if (t != CV_8UC3 && t != CV_32FC3 && t != CV_8UC1 && t != CV_32FC1)
      invalid(std::string(m == &left ? "left" : "right") + " image is " + cv::typeToString(t) +
              "; StereoPSMNet takes CV_8UC3 BGR, CV_32FC3 RGB in [0, 1], or grey CV_8UC1 / CV_32FC1");
  }
  if (left.type() != right.type())
    invalid("left and right images differ in type (" + cv::typeToString(left.type()) + " and " +
            cv::typeToString(right.type()) + "): give both grey or both colour, of one depth");
  if (left.channels() == 1) {
    cv::cvtColor(left, l3, cv::COLOR_GRAY2BGR);
    cv::cvtColor(right, r3, cv::COLOR_GRAY2BGR);
  } else {
    l3 = left, r3 = right;
  }
}

}  // namespace

cv::Ptr<StereoPSMNet> StereoPSMNet::create(const std::string& weights, int numDisparities, bool alignCorners,
                                           const ModelOptions& options) {
  return cv::makePtr<StereoPSMNet>(weights, numDisparities, alignCorners, options);
}

StereoPSMNet::StereoPSMNet(const std::string& weights, int numDisparities, bool alignCorners,
                           const ModelOptions& options)
    : impl_((check_disparities(options.architecture, numDisparities), std::make_unique<Impl>(weights, options))) {
  check_disparities(impl_->model.architecture(), numDisparities);  // the multiple of 16 once the network is known
  impl_->options.max_disparity = numDisparities;
  impl_->options.align_corners = alignCorners;
}

StereoPSMNet::~StereoPSMNet() = default;

void StereoPSMNet::compute(cv::InputArray left, cv::InputArray right, cv::OutputArray disparity) {
  // Every failure is a psmnet::Error: OpenCV's own (an InputArray it cannot map, an output it cannot make)
  // becomes InvalidArgument with its message.
  try {
    cv::Mat l, r;
    to_three_channels(left.getMat(), right.getMat(), l, r);
    cv::Mat d = impl_->model.infer(l, r, impl_->options);
    if (impl_->disparity_type == CV_32F) {
      d.copyTo(disparity);
    } else {
      d.convertTo(disparity, CV_16S, double(cv::StereoMatcher::DISP_SCALE));  // rounds, saturates
    }
  } catch (const cv::Exception& e) {
    invalid("StereoPSMNet::compute: " + e.err + " (OpenCV, in " + e.func + ")");
  }
}

int StereoPSMNet::getNumDisparities() const { return impl_->options.max_disparity; }
void StereoPSMNet::setNumDisparities(int numDisparities) {
  check_disparities(impl_->model.architecture(), numDisparities);
  impl_->options.max_disparity = numDisparities;
}
int StereoPSMNet::getDisparityType() const { return impl_->disparity_type; }
void StereoPSMNet::setDisparityType(int type) {
  if (type != CV_16S && type != CV_32F)
    throw Error(ErrorCode::InvalidArgument, "StereoPSMNet disparity type must be CV_16S or CV_32F, got " +
                                                cv::typeToString(type));
  impl_->disparity_type = type;
}
bool StereoPSMNet::getAlignCorners() const { return impl_->options.align_corners; }
void StereoPSMNet::setAlignCorners(bool alignCorners) { impl_->options.align_corners = alignCorners; }
std::size_t StereoPSMNet::getMaxMemory() const { return impl_->options.max_memory_bytes; }
void StereoPSMNet::setMaxMemory(std::size_t bytes) { impl_->options.max_memory_bytes = bytes; }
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
