// PSMNet's input preprocessing on the device (kernels/preprocess.cl): an 8-bit BGR image as cv::imread
// returns it -> 3 x 1 x Hp x Wp float RGB, x / 255 then (x - mean) / std with ImageNet's mean and std, and
// PSMNet's zero padding at the top and the right up to multiples of 16.
#pragma once
#include <string>

#include "cl/runtime.hpp"
#include "ops/tensor.hpp"

namespace psmnet::ops {

struct PaddedSize {
  int hp = 0, wp = 0;  // h and w rounded up to multiples of 16
  int top_pad = 0;     // hp - h: zero rows above the image
  int right_pad = 0;   // wp - w: zero columns right of it
};

class Preprocess {
 public:
  static constexpr float kMean[3] = {0.485f, 0.456f, 0.406f};  // R, G, B
  static constexpr float kStd[3] = {0.229f, 0.224f, 0.225f};

  // Computes and uploads the 3 x 256 value table (see kernels/preprocess.cl).
  explicit Preprocess(ocl::Runtime& rt);

  // PSMNet's padding: h, w >= 1, else InvalidArgument.
  static PaddedSize padded_size(int h, int w);

  // bgr8: at least h * w * 3 bytes, row-major H x W x 3 (B, G, R), from byte 0 (cv::Mat::data of a
  // continuous CV_8UC3 image). out: 3 x 1 x Hp x Wp with {Hp, Wp} = padded_size(h, w); every element is
  // written. validate throws InvalidArgument naming label and the shapes unless they are so; run only
  // enqueues.
  void validate(const cl::Buffer& bgr8, int h, int w, const TensorView& out, const std::string& label) const;
  void run(ocl::Runtime& rt, const cl::Buffer& bgr8, int h, int w, const TensorView& out, const std::string& label);

  // Float RGB input (h rows of w x 3 floats, `row_stride` floats apart, already x / 255): the same tensor
  // computed on the host with the same float operations as the device table ((x - mean[c]) / std[c], zero
  // padding at the top and the right), written into out (3 x 1 x Hp x Wp, as validate accepts it).
  static void upload_float_rgb(ocl::Runtime& rt, const float* rgb, std::size_t row_stride, int h, int w,
                               const TensorView& out);

 private:
  cl::Buffer lut_;
  cl::Kernel kernel_;
};

}  // namespace psmnet::ops
