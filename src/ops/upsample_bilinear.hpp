// Bilinear upsampling C x h x w -> C x H x W with PyTorch's F.interpolate(mode="bilinear") semantics for
// either align_corners, on kernels/upsample.cl. Used by PSMNet's SPP to bring the pooled branches back to
// the feature resolution, writing straight into a channel slice of the concatenated tensor.
#pragma once
#include <string>

#include "cl/runtime.hpp"
#include "ops/tensor.hpp"

namespace psmnet::ops {

// PyTorch's per-axis scale for linear interpolation from `in` to `out` samples, in float:
// align_corners ? (out > 1 ? float(in - 1) / (out - 1) : 0) : float(in) / out.
float linear_scale(int in, int out, bool align_corners);

class UpsampleBilinear {
 public:
  UpsampleBilinear(ocl::Runtime& rt, bool align_corners);

  bool align_corners() const { return align_corners_; }

  // in: C x 1 x h x w; out: C x 1 x H x W (any H, W >= 1, also smaller than h, w: PyTorch's formula is
  // used as is). out may be a channel slice of a larger tensor: only its C x H x W elements are written.
  // Validates shapes (InvalidArgument naming label and the shapes). Enqueues only.
  // validate throws InvalidArgument naming label unless the views fit (ops/validate.hpp); run only enqueues.
  void validate(const TensorView& in, const TensorView& out, const std::string& label) const;
  void run(ocl::Runtime& rt, const TensorView& in, const TensorView& out, const std::string& label);

 private:
  bool align_corners_;
  cl::Kernel kernel_;
};

}  // namespace psmnet::ops
