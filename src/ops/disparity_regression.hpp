// PSMNet's head as one kernel (kernels/regression.cl): trilinear upsampling of the final 1/4-resolution
// cost to maxdisp x H x W (PyTorch F.interpolate(mode="trilinear"), either align_corners), softmax over
// disparities and the expected disparity sum_d d * p_d, with the crop of PSMNet's top/right padding, without
// materialising the full-resolution volume. Optionally also the confidence max_d p_d.
#pragma once
#include <string>

#include "cl/runtime.hpp"
#include "ops/tensor.hpp"

namespace psmnet::ops {

class DisparityRegression {
 public:
  // Most coarse disparity levels (D4 = maxdisp / 4): the network's max disparity 1024 (validate_size).
  // The kernel holds D4 values per pixel in a private array of -DMAX_D4 and 4 * MAX_D4 taps in local
  // memory (16 bytes each, 16 KiB at 256): it is built for 64 levels, and again for the next multiple of 64
  // when a cost is deeper.
  static constexpr int kMaxCoarseLevels = 256;
  static constexpr int kLevelsStep = 64;

  // vec: output pixels per work-item, one per vector lane (-DVEC: 1, 4, 8 or 16); 0 = the device default
  // (16 on CPUs, where PoCL does not vectorise this loop-heavy kernel across work-items by itself; 1 on
  // GPUs). Other values throw InvalidArgument.
  DisparityRegression(ocl::Runtime& rt, bool align_corners, int vec = 0);

  bool align_corners() const { return align_corners_; }
  int vec() const { return vec_; }

  // cost: 1 x D4 x H4 x W4 (the final 1/4-resolution cost), D4 <= kMaxCoarseLevels; maxdisp == 4 * D4.
  // The full-resolution map is H x W = 4*H4 x 4*W4; output pixel (oy, ox) of disparity (1 x 1 x out_h x out_w)
  // is full-resolution pixel (oy + top_pad, ox), so out_h + top_pad <= H and out_w <= W (PSMNet crops its
  // top padding and the columns right of out_w). confidence (same shape, or nullptr) gets max_d p_d.
  // validate throws InvalidArgument naming label and the shapes unless they are so; run only enqueues (it
  // builds the deeper program first when the cost has more levels than the kernels hold).
  void validate(const TensorView& cost, int maxdisp, int top_pad, const TensorView& disparity,
                const TensorView* confidence, const std::string& label) const;
  void run(ocl::Runtime& rt, const TensorView& cost, int maxdisp, int top_pad, const TensorView& disparity,
           const TensorView* confidence, const std::string& label);

 private:
  void build(ocl::Runtime& rt, int levels);

  bool align_corners_;
  int vec_;
  int levels_ = 0;  // the MAX_D4 the kernels were built with
  cl::Kernel kernel_, kernel_conf_;
};

}  // namespace psmnet::ops
