// Winograd for the 3x3x3, stride-1, pad-1 3D convs: F(4x4, 3x3) over H x W and a direct sum over the three
// depth taps, with the semantics of Conv3d::run (folded BatchNorm bias, optional residual add, ReLU after
// the add, residual possibly the output itself). out[d] = sum_kd conv2d(in[d + kd - 1], W[:, :, kd]).
//
// One kernel, wino3d_fused (kernels/conv2d_winograd.cl, the 2D op's program, built with nt 2 for the
// default tile): a work-group takes one GEMM tile block (nt vectors of 16 tiles) over a range of output
// slices. Per slice it transforms the new input slice's part of the block (the 2D op's input transform)
// into its own ring of three V slots, runs the GEMM with K = 3 * cin (the slots of slices d - 1, d, d + 1;
// U = G g G^T, transformed on the host in double, is [36][cout][3 * cin]) and the output transform with
// bias, residual and ReLU. So V never leaves the core's cache and M never goes to memory; every input slice
// is transformed once per depth range (the ranges, which keep both cores busy where there are few tile
// blocks, transform the two slices at their start again). The workspace is the rings: 3 V slices' worth
// per depth range.
#pragma once
#include <cstddef>
#include <string>
#include <vector>

#include "cl/runtime.hpp"
#include "ops/conv2d_winograd.hpp"
#include "ops/conv3d.hpp"
#include "ops/stream_store.hpp"
#include "ops/tensor.hpp"

namespace psmnet::ops {

class Conv3dWinograd {
 public:
  // weights [cout][cin][3][3][3] (PyTorch order, BatchNorm folded), bias [cout]; spec.stride must be 1.
  // depth_ranges: depth ranges (work-groups along D) per tile block (1..64; 0: default_depth_ranges for the
  // device's compute units).
  // tiles: the GEMM register tile, co and nt (0: co 8, nt 2); wg_x and wg_y are not used. Throws
  // psmnet::Error(InvalidArgument).
  Conv3dWinograd(ocl::Runtime& rt, const Conv3dSpec& spec, const std::vector<float>& weights,
                 const std::vector<float>& bias, int depth_ranges = 0, const WinogradTiles& tiles = {});

  static constexpr std::size_t kWorkspaceBudget = std::size_t(48) << 20;
  // Enough depth ranges that the tile blocks x ranges make 2 work-groups per compute unit (1 where the
  // blocks do), as far as the workspace budget allows.
  static int default_depth_ranges(const Conv3dSpec& spec, int nt, int h, int w, unsigned compute_units);

  static bool supports(const Conv3dSpec& spec);
  // Whether PSMNet may run this layer with Winograd (32+ channels, stride 1): the network gives such a layer
  // both forms, and each graph picks one (preferred at its size, or what `tune` chose for the class).
  static bool considered(const Conv3dSpec& spec);
  // Whether Winograd beats the direct Conv3d for a layer of h x w slices, any depth: where one depth
  // range's workspace fits kWorkspaceBudget (measured; see .cpp).
  static bool preferred(const Conv3dSpec& spec, int h, int w);

  const Conv3dSpec& spec() const { return spec_; }
  const WinogradTiles& tiles() const { return tiles_; }
  // The depth ranges run() uses for h x w slices.
  int depth_ranges(int h, int w) const {
    return depth_ranges_ > 0 ? depth_ranges_ : default_depth_ranges(spec_, tiles_.nt, h, w, compute_units_);
  }

  // Floats of workspace run() needs for h x w slices (any depth); the static form is the most over every
  // nt the schema allows with the default ranges on compute_units, what the graph builder reserves.
  std::size_t workspace_floats(int h, int w) const;
  static std::size_t workspace_floats(const Conv3dSpec& spec, int h, int w, unsigned compute_units);
  // The fused GEMM's FLOPs for a d x h x w output (multiply-add = 2): 36 positions x 3 cin (the depth taps)
  // x cout per 4x4 tile of each plane, a quarter of the direct conv's 27 x 16 per tile.
  static double gemm_flops(const Conv3dSpec& spec, int d, int h, int w);
  // The default GEMM tile (co 8 x nt 2; the 2D op's work-group fields, unused here).
  static WinogradTiles default_tiles();

  // As Conv3d::validate and run; workspace: at least workspace_floats(in.h, in.w) floats, 64-byte aligned, disjoint
  // from in, out and residual. Enqueues one kernel under `label`.
  // validate() is called once per plan; run() enqueues on views it accepted.
  void validate(const TensorView& in, const TensorView& out, const TensorView* residual, const TensorView& workspace,
                const std::string& label) const;
  void run(ocl::Runtime& rt, const TensorView& in, const TensorView& out, const TensorView* residual,
           const TensorView& workspace, const std::string& label);

  // Which outputs run stores past the caches (ops/stream_store.hpp; the device's rule unless set: tests).
  void set_stream_stores(const StreamStores& s) { stream_ = s; }

  double flops(int d, int h, int w) const { return Conv3d::flops(spec_, d, h, w); }  // the direct conv's
  std::size_t weight_bytes() const { return weight_bytes_; }
  static std::size_t weight_bytes(const Conv3dSpec& spec);

 private:
  struct Layout {
    int th = 0, twg = 0, blocks = 0;  // tile rows, 16-tile groups per row, GEMM tile blocks per slice
    std::size_t ps = 0;               // floats of one position's rows in a V slot (cin x nt * 16, padded)
    std::size_t ring = 0;             // floats of a work-group's ring: 3 slots x 36 positions
  };
  static Layout layout(const Conv3dSpec& s, int nt, int h, int w);
  static std::size_t workspace_floats(const Conv3dSpec& s, int nt, int ranges, int h, int w);

  Conv3dSpec spec_;
  int depth_ranges_ = 0;  // 0: by size
  unsigned compute_units_ = 0;  // the device's
  WinogradTiles tiles_;
  StreamStores stream_;
  int co_blocks_ = 0;
  cl::Buffer u_, bias_;
  std::size_t weight_bytes_ = 0;
  cl::Kernel kernel_;
};

}  // namespace psmnet::ops
