// ConvTranspose3d, kernel 3, stride 2, padding 1, output_padding 1 (out = 2 * in per axis), computed as a
// gather by output parity (no zero insertion), with a fused bias + residual + ReLU epilogue.
// Kernels: kernels/deconv3d.cl. Enqueue only: nothing here waits for the device.
#pragma once
#include <cstddef>
#include <map>
#include <string>
#include <vector>

#include "cl/runtime.hpp"
#include "ops/tensor.hpp"

namespace psmnet::ops {

struct Deconv3dSpec {
  int cin = 0, cout = 0;
  bool relu = false;
};

class Deconv3d {
 public:
  // weights [cin][cout][3][3][3] (PyTorch ConvTranspose3d order, BatchNorm folded per cout), bias [cout].
  // Throws InvalidArgument for a bad spec or wrongly sized weights/bias.
  Deconv3d(ocl::Runtime& rt, const Deconv3dSpec& spec, const std::vector<float>& weights,
           const std::vector<float>& bias);

  const Deconv3dSpec& spec() const { return spec_; }

  // out = act(deconv(in) + bias [+ residual]), ReLU after the residual add. in: cin x D x H x W,
  // out and residual: cout x 2D x 2H x 2W. residual may be out itself.
  void run(ocl::Runtime& rt, const TensorView& in, const TensorView& out, const TensorView* residual,
           const std::string& label);

  double flops(int in_d, int in_h, int in_w) const {  // useful FLOPs: 2 * cin * cout * 27 per input voxel
    return 2.0 * spec_.cin * spec_.cout * 27.0 * in_d * in_h * in_w;
  }
  // Device bytes of the re-laid (zero-padded to the channel tile) weights and bias.
  std::size_t weight_bytes() const;

  // Register tile: tile_co output channels (1, 2, 4, 8 or 16) x tile_x outputs of one x parity (1..16).
  void set_tiles(ocl::Runtime& rt, int tile_co, int tile_x, int vectors = 1);
  int tile_co() const { return tco_; }
  int tile_x() const { return tx_; }

 private:
  cl::Kernel& kernel(ocl::Runtime& rt, bool residual);

  Deconv3dSpec spec_;
  std::vector<float> weights_;  // PyTorch order, kept so set_tiles can re-lay them out
  std::vector<float> bias_;
  int tco_ = 16, tx_ = 8, nv_ = 1;
  cl::Buffer wt_buf_, bias_buf_;
  std::map<std::string, cl::Kernel> kernels_;  // by build options
};

}  // namespace psmnet::ops
