// PSMNet's cost-volume conv (Conv3d::run_cost_volume: the 2C x D x H x W volume of the C-channel left and
// right features, never built, through a 3x3x3 pad-1 conv, folded BatchNorm bias, optional ReLU) by
// linearity. The volume is shifted copies of two 2D maps, so per depth tap the conv is a 2D conv done once
// instead of once per disparity: A = conv2d(left, W[:, :C]) and B = conv2d(right, W[:, C:]), each C -> 3 x
// cout (one block per depth tap, by ops::Conv2d), plus a few edge columns where x' >= d cuts a 3-tap row
// (kernel cvs_edges); kernel cvs_combine then writes each output once: bias + the three depth taps' A and B
// terms read at d' and x - d', ReLU. About 2 x 2 x C x 9 x 3 cout x H x W FLOPs (0.9 GFLOP at 256x512)
// instead of the direct conv's 43.5; the graph still counts the direct conv's FLOPs.
// Kernels: kernels/cost_volume_split.cl (with its maths), kernels/conv2d.cl.
#pragma once
#include <cstddef>
#include <string>
#include <vector>

#include "cl/runtime.hpp"
#include "ops/conv2d.hpp"
#include "ops/conv3d.hpp"
#include "ops/tensor.hpp"

namespace psmnet::ops {

class CostVolumeSplit {
 public:
  // spec as Conv3d's cost-volume conv: stride 1, even cin = 2C, float features in (spec.storage Float; the
  // output may be half, spec.out_storage). weights [cout][cin][3][3][3] (PyTorch order, BatchNorm folded),
  // bias [cout]; re-laid out on the host for the two 2D convs and the edge columns, uploaded once.
  // Throws psmnet::Error(InvalidArgument) for a spec it cannot run or wrongly sized weights. tiles: the
  // register tile of the two 2D convs (fields 0: Conv2d's default for conv2d_spec(spec)).
  CostVolumeSplit(ocl::Runtime& rt, const Conv3dSpec& spec, const std::vector<float>& weights,
                  const std::vector<float>& bias, const Conv2dTiles& tiles = {});

  // The spec of each of the two 2D convs: C -> 3 x cout, 3x3, pad 1 (output channel kd * cout + o).
  static Conv2dSpec conv2d_spec(const Conv3dSpec& spec);

  const Conv3dSpec& spec() const { return spec_; }

  // Floats of workspace run() needs for h x w features and `disparities` levels; without them, enough for
  // any number of levels (the graph's, which sizes workspaces by the output's h and w).
  static std::size_t workspace_floats(const Conv3dSpec& spec, int h, int w, int disparities);
  static std::size_t workspace_floats(const Conv3dSpec& spec, int h, int w);

  // As Conv3d::validate_cost_volume (left/right: C x 1 x H x W, out: cout x disparities x H x W), and the
  // workspace: at least workspace_floats(...) floats, 64-byte aligned, disjoint from the features and the
  // output. validate() is called once per plan; run() enqueues (two conv2d, the edges, the combine) on
  // views it accepted, all under `label`.
  void validate(const TensorView& left, const TensorView& right, int disparities, const TensorView& out,
                const TensorView& workspace, const std::string& label) const;
  void run(ocl::Runtime& rt, const TensorView& left, const TensorView& right, int disparities, const TensorView& out,
           const TensorView& workspace, const std::string& label);

  double flops(int d, int h, int w) const { return Conv3d::flops(spec_, d, h, w); }  // the direct conv's
  std::size_t weight_bytes() const { return weight_bytes_; }
  static std::size_t weight_bytes(const ocl::DeviceInfo& device, const Conv3dSpec& spec, const Conv2dTiles& tiles = {});

 private:
  struct Layout {
    int j = 0;                       // edge columns per row: min(disparities, w + 1)
    std::size_t a = 0, b = 0, e = 0;  // offsets of A, B and the edge columns (multiples of 16 floats)
    std::size_t floats = 0;
  };
  static Layout layout(const Conv3dSpec& spec, int h, int w, int disparities);

  Conv3dSpec spec_;
  Conv2d left_, right_;
  cl::Buffer edge_weights_, bias_;
  std::size_t weight_bytes_ = 0;
  cl::Kernel edges_, combine_;
};

}  // namespace psmnet::ops
