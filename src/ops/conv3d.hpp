// 3x3x3 convolution (padding 1, dilation 1, stride 1 or 2) with a fused bias + residual + ReLU epilogue,
// and the same convolution reading PSMNet's cost volume implicitly from the left/right features.
// Kernels: kernels/conv3d.cl. Enqueue only: nothing here waits for the device.
#pragma once
#include <cstddef>
#include <map>
#include <string>
#include <vector>

#include "cl/runtime.hpp"
#include "ops/tensor.hpp"

namespace psmnet::ops {

struct Conv3dSpec {
  int cin = 0, cout = 0;
  int stride = 1;
  bool relu = false;
};

class Conv3d {
 public:
  // weights [cout][cin][3][3][3] (PyTorch order, BatchNorm folded), bias [cout].
  // Throws InvalidArgument for a bad spec or wrongly sized weights/bias.
  Conv3d(ocl::Runtime& rt, const Conv3dSpec& spec, const std::vector<float>& weights, const std::vector<float>& bias);

  const Conv3dSpec& spec() const { return spec_; }
  int out_size(int in) const { return (in + 2 - 3) / spec_.stride + 1; }

  // out = act(conv(in) + bias [+ residual]), ReLU after the residual add. in: cin x D x H x W,
  // out and residual: cout x out_size(D) x out_size(H) x out_size(W). residual may be out itself.
  void run(ocl::Runtime& rt, const TensorView& in, const TensorView& out, const TensorView* residual,
           const std::string& label);

  // The conv whose input is the cost volume, never materialised (stride must be 1, cin = 2 * C):
  //   cost[ci][d][y][x] = x >= d ? left[ci][y][x] : 0 (ci < C), x >= d ? right[ci - C][y][x - d] : 0 (ci >= C)
  // left/right: C x 1 x H x W; out: cout x disparities x H x W.
  void run_cost_volume(ocl::Runtime& rt, const TensorView& left, const TensorView& right, int disparities,
                       const TensorView& out, const std::string& label);

  double flops(int od, int oh, int ow) const {  // 2 * cin * 27 * cout per output voxel
    return 2.0 * spec_.cin * 27.0 * spec_.cout * od * oh * ow;
  }
  // Device bytes of the re-laid (zero-padded to the channel tile) weights and bias.
  std::size_t weight_bytes() const;

  // Register tile: `vectors` (1..4) vectors of tile_co output channels (1, 2, 4, 8 or 16) x tile_w voxels
  // along W (1..16). The constructor picks defaults (see conv3d.cpp); set_tiles overrides them (tests,
  // tuning) and re-lays the weights out.
  void set_tiles(ocl::Runtime& rt, int tile_co, int tile_w, int vectors = 1);
  int tile_co() const { return tco_; }
  int tile_w() const { return tw_; }
  int tile_vectors() const { return nv_; }

 private:
  cl::Kernel& kernel(ocl::Runtime& rt, bool residual, bool cost_volume);

  Conv3dSpec spec_;
  std::vector<float> weights_;  // PyTorch order, kept so set_tiles can re-lay them out
  std::vector<float> bias_;
  int tco_ = 16, tw_ = 8, nv_ = 1;
  cl::Buffer wt_buf_, bias_buf_;
  std::map<std::string, cl::Kernel> kernels_;  // by build options
};

namespace detail {

// The vector width for cout output channels: the smallest of 1, 2, 4, 8, 16 that covers cout (16 above).
int default_tile_co(int cout);

// [cout][cin][27] weights (`co_stride`/`ci_stride` floats apart) re-laid out as
// [ceil(cout / tco)][kz][ky][cin][kx][tco], zero-padded; bias padded the same way.
std::vector<float> relayout_weights(const std::vector<float>& w, int cin, int cout, int tco, std::size_t co_stride,
                                    std::size_t ci_stride);
std::vector<float> pad_bias(const std::vector<float>& b, int cout, int tco);

// Throws InvalidArgument "<label>: <what> is <shape>, expected <want>" unless v is c x d x h x w, and
// when the view has no buffer, a negative offset, or does not fit in its buffer.
void check_view(const std::string& label, const char* what, const TensorView& v, int c, int d, int h, int w);
// Throws InvalidArgument when a and b share a buffer and their element ranges overlap.
void check_disjoint(const std::string& label, const char* what_a, const TensorView& a, const char* what_b,
                    const TensorView& b);
// Throws InvalidArgument when n exceeds the int range that the kernels index with.
void check_int_range(const std::string& label, double n);

}  // namespace detail
}  // namespace psmnet::ops
