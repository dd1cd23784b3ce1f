// 2D convolution (NCHW, N = 1) with folded BatchNorm bias, optional residual add and ReLU, on one
// register-tiled OpenCL kernel (kernels/conv2d.cl). Used by PSMNet's feature extractor and SPP.
#pragma once
#include <cstddef>
#include <string>
#include <vector>

#include "cl/runtime.hpp"
#include "ops/tensor.hpp"
#include "ops/tile_schema.hpp"

namespace psmnet::ops {

struct Conv2dSpec {
  int cin = 0, cout = 0, kernel = 3;  // kernel 3 or 1
  int stride = 1, dilation = 1, pad = 1;
  bool relu = false;
};

// Register tile of one work-item: co output channels (1, 2, 4, 8, 16: one OpenCL vector; 32: two) x px output
// pixels along W, and the work-group shape wg_x x wg_y (tile columns x output rows). 0 = let the host pick
// (see Conv2d::default_tiles). The fields and their -D options: Conv2d::schema().
struct Conv2dTiles {
  int co = 0, px = 0;
  int wg_x = 0, wg_y = 0;
};

class Conv2d {
 public:
  // weights: [cout][cin][kernel][kernel] (PyTorch order, BatchNorm already folded in); bias: [cout].
  // Re-lays the weights out for the kernel and uploads them. Throws psmnet::Error(InvalidArgument) on bad
  // sizes. `tiles` overrides the register tile (tests and tuning); the default lets the host pick.
  Conv2d(ocl::Runtime& rt, const Conv2dSpec& spec, const std::vector<float>& weights,
         const std::vector<float>& bias, const Conv2dTiles& tiles = {});

  const Conv2dSpec& spec() const { return spec_; }
  const Conv2dTiles& tiles() const { return tiles_; }  // the tile actually used
  // PyTorch: (in + 2*pad - dilation*(kernel-1) - 1)/stride + 1 (may be <= 0 for too small inputs).
  int out_size(int in) const { return out_size(spec_, in); }
  static int out_size(const Conv2dSpec& spec, int in);

  // out = act(conv(in) + bias [+ residual]); act = ReLU if spec.relu (applied AFTER the residual add).
  // in: cin x 1 x H x W; out: cout x 1 x out_size(H) x out_size(W); residual (may be nullptr): same shape
  // as out. out may be a channel slice of a larger tensor (its offset points into it). validate throws
  // InvalidArgument naming label and the shape unless the views are so (ops/validate.hpp; the static form
  // is also Conv2dWinograd's); run only enqueues (no finish), on views validate accepted.
  void validate(const TensorView& in, const TensorView& out, const TensorView* residual, const std::string& label) const {
    validate(spec_, in, out, residual, label);
  }
  static void validate(const Conv2dSpec& spec, const TensorView& in, const TensorView& out, const TensorView* residual,
                       const std::string& label);
  void run(ocl::Runtime& rt, const TensorView& in, const TensorView& out, const TensorView* residual,
           const std::string& label);

  // 2*cin*k*k*cout*out_h*out_w: the direct conv's FLOPs, which every form of the layer is counted at.
  static double flops(const Conv2dSpec& spec, int out_h, int out_w);
  double flops(int out_h, int out_w) const { return flops(spec_, out_h, out_w); }
  std::size_t weight_bytes() const;          // device bytes of weights+bias (padded layout)
  // The same for a spec and a (resolved, see tile_problem) tile, without building the op.
  static std::size_t weight_bytes(const Conv2dSpec& spec, const Conv2dTiles& tiles);
  // `tiles` with its 0 fields set to the defaults of this device and spec.
  static Conv2dTiles resolve(const ocl::DeviceInfo& device, const Conv2dSpec& spec, const Conv2dTiles& tiles);
  // "" when a (resolved) tile can run on the device, else why not.
  static std::string tile_problem(const ocl::DeviceInfo& device, const Conv2dTiles& tiles);

  // The tile the host picks for this spec on this device.
  static Conv2dTiles default_tiles(const ocl::DeviceInfo& device, const Conv2dSpec& spec);
  static const TileSchema<Conv2dTiles>& schema();
  // What `tune` times: the default, then the schema's tries that fit this spec.
  static std::vector<Conv2dTiles> candidates(const ocl::DeviceInfo& device, const Conv2dSpec& spec);

 private:
  Conv2dSpec spec_;
  Conv2dTiles tiles_;
  int co_blocks_ = 0;
  cl::Buffer weights_, bias_;
  std::size_t weight_bytes_ = 0;
  cl::Kernel kernel_;
  cl::NDRange local_;
};

}  // namespace psmnet::ops
