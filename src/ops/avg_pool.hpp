// AvgPool2d with kernel = stride = k, no padding, floor mode (PSMNet's SPP branches use k = 8, 16, 32, 64),
// on kernels/pool.cl.
#pragma once
#include <string>

#include "cl/runtime.hpp"
#include "ops/tensor.hpp"

namespace psmnet::ops {

class AvgPool2d {
 public:
  // The kernel for window k (>= 1; one program for every k). Throws psmnet::Error(InvalidArgument) for k < 1.
  AvgPool2d(ocl::Runtime& rt, int k);

  int k() const { return k_; }
  // Output size along one axis: floor(in / k) (edge cells that do not fill a window are dropped).
  int out_size(int in) const { return in / k_; }

  // in: C x 1 x H x W; out: C x 1 x floor(H/k) x floor(W/k), both at least 1 x 1. out may be a channel slice
  // of a larger tensor. Validates shapes (InvalidArgument naming label and the shapes). Enqueues only.
  // validate throws InvalidArgument naming label unless the views fit (ops/validate.hpp); run only enqueues.
  void validate(const TensorView& in, const TensorView& out, const std::string& label) const;
  void run(ocl::Runtime& rt, const TensorView& in, const TensorView& out, const std::string& label);

 private:
  int k_;
  cl::Kernel kernel_;
};

}  // namespace psmnet::ops
