// PSMNet's explicit concatenation cost volume (left features and right features shifted by each disparity,
// zero where x < d), on kernels/cost_volume.cl.
#pragma once
#include <string>

#include "cl/runtime.hpp"
#include "ops/tensor.hpp"

namespace psmnet::ops {

class CostVolume {
 public:
  // chunks: how many 16-wide x chunks one work-item copies (tests and tuning); 0 = the device default
  // (a whole row on CPUs, 1 on GPUs). Negative values throw InvalidArgument.
  explicit CostVolume(ocl::Runtime& rt, int chunks = 0);

  // left, right: C x 1 x H x W; out: 2C x D x H x W with D = out.d (PSMNet: maxdisp / 4) the number of
  // disparities, D >= 1 (D > W is allowed: those slices are all zero). Every output element is written.
  // validate throws InvalidArgument naming label and the shapes unless they are so; run only enqueues.
  void validate(const TensorView& left, const TensorView& right, const TensorView& out, const std::string& label) const;
  void run(ocl::Runtime& rt, const TensorView& left, const TensorView& right, const TensorView& out,
           const std::string& label);

 private:
  int chunks_;
  cl::Kernel kernel_;
};

}  // namespace psmnet::ops
