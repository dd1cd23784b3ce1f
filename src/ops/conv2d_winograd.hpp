// Winograd F(4x4, 3x3) 2D convolution (NCHW, N = 1) for 3x3, stride-1 convs with dilation 1 or 2, with the
// same semantics as Conv2d::run (folded BatchNorm bias, optional residual add, ReLU after the add, output
// possibly a channel slice, residual possibly the output itself). kernels/conv2d_winograd.cl: input
// transform, 36 GEMMs over the tile positions, output transform with the fused epilogue.
//
// Scratch: the transformed input V and the GEMM output M live in a caller-provided workspace view
// (workspace_floats), so the memory planner places it like any tensor (graph::Node::workspace). Where V + M
// of the whole map would pass the workspace budget (large images), the op runs in chunks of tile rows
// through a workspace of one chunk: the same result, bit for bit.
#pragma once
#include <cstddef>
#include <string>
#include <vector>

#include "cl/runtime.hpp"
#include "ops/conv2d.hpp"
#include "ops/tensor.hpp"
#include "ops/tile_schema.hpp"

namespace psmnet::ops {

// What the 2D op and ops::Conv3dWinograd (the same kernels on depth slices) share.
namespace winograd {
// U = G g G^T of one 3x3 kernel g (row-major), in double: 36 values, position p = 6 a + b.
void transform_kernel(const float* g, double u[36]);
// floats rounded up to an odd number of 64-byte lines (16 floats), so that the 36 planes one work-item
// reads or writes, and the rows of one GEMM block, fall into distinct L1 sets.
std::size_t odd_lines(std::size_t floats);
// The workspace checks of both ops: ops::check_workspace, and disjoint from the op's tensors.
void check_workspace(const std::string& label, const TensorView& workspace, std::size_t needed, const TensorView& in,
                     const TensorView& out, const TensorView* residual);
}  // namespace winograd

// GEMM register tile: co output channels x nt vectors of 16 tiles, and the GEMM's work-group: wg_x tile
// blocks x wg_y work-items along the co blocks, each looping over the co blocks wg_y apart, so one group
// covers all co blocks and a block of V is read from memory once. 0 = the default (8, 3, 8, 4). The fields
// and their -D options: Conv2dWinograd::schema().
// in_lanes: the tiles per work-item of the input transform (conv2d_winograd.cl's wino_input, -DWIN_LANES),
// 16 (float16 vectors) or 8 (float8, for CPUs with 8-float registers); 0 = the device's: 8 where
// register_lanes is 8, else 16. It changes neither V's layout nor the GEMM.
struct WinogradTiles {
  int co = 0, nt = 0;
  int wg_x = 0, wg_y = 0;
  int in_lanes = 0;
};

// How the input and output transforms run (the GEMM between them is the same): Vectors, 16 tiles of a row
// per work-item in float16 vectors, work-groups along channels (conv2d_winograd.cl: the CPU form); Pixels,
// one tile per work-item, work-groups along the tiles of a row (conv2d_winograd_px.cl: the GPU form,
// OpType::Conv2dWinogradPixels, whose work-items read neighbouring windows and write consecutive floats).
enum class WinogradTransforms { Vectors, Pixels };

class Conv2dWinograd {
 public:
  // weights: [cout][cin][3][3] (PyTorch order, BatchNorm folded); bias: [cout]. The weights are
  // transformed (U = G g G^T) on the host in double, once. spec: kernel 3, stride 1, dilation 1 or 2,
  // any pad >= 0. Throws psmnet::Error(InvalidArgument) otherwise.
  // workspace_budget_bytes: the most V + M may take (chunks of tile rows above it; tests pass less).
  Conv2dWinograd(ocl::Runtime& rt, const Conv2dSpec& spec, const std::vector<float>& weights,
                 const std::vector<float>& bias, const WinogradTiles& tiles = {},
                 std::size_t workspace_budget_bytes = kWorkspaceBudget,
                 WinogradTransforms transforms = WinogradTransforms::Vectors);

  // 256 MiB: at 384x1248 the largest layer (lastconv, 320->128 at 96x312) needs 124 MB and runs in one
  // pass; at 4000x3000 it needs 3.1 GB, which alone kept the feature net from a 4 GiB device.
  static constexpr std::size_t kWorkspaceBudget = std::size_t(256) << 20;

  // Whether a spec can run here at all.
  static bool supports(const Conv2dSpec& spec);
  // Whether PSMNet should run this layer with Winograd instead of the direct Conv2d (measured; see .cpp).
  static bool preferred(const Conv2dSpec& spec);

  const Conv2dSpec& spec() const { return spec_; }
  const WinogradTiles& tiles() const { return tiles_; }
  static WinogradTiles default_tiles();
  static const TileSchema<WinogradTiles>& schema();
  // tiles.in_lanes, 0 resolved for the device (this op's and Conv3dWinograd's input transform).
  static int input_lanes(const ocl::DeviceInfo& device, const WinogradTiles& tiles);
  // What `tune` times for a GEMM (this op's or Conv3dWinograd's): def, then the schema's tries that fit.
  static std::vector<WinogradTiles> gemm_candidates(const ocl::DeviceInfo& device, int cout, const WinogradTiles& def);
  // "" when this op can run `tiles` (0 fields taken as the defaults) on the device, else why not.
  static std::string tile_problem(const ocl::DeviceInfo& device, const Conv2dSpec& spec, WinogradTiles tiles);
  int out_size(int in) const { return in + 2 * spec_.pad - 2 * spec_.dilation; }

  // Floats of workspace run() needs for an out_h x out_w output (V then M), for the default tiles; the
  // static form is what the graph builder reserves.
  std::size_t workspace_floats(int out_h, int out_w) const;
  static std::size_t workspace_floats(const Conv2dSpec& spec, int out_h, int out_w);
  // The GEMM's FLOPs for an out_h x out_w output (multiply-add = 2): 36 positions x cin x cout per 4x4
  // output tile of the (dilated) tile lattice, a quarter of the direct conv's 9 x 16 per tile.
  static double gemm_flops(const Conv2dSpec& spec, int out_h, int out_w);

  // As Conv2d::validate and run; workspace: a view of at least workspace_floats(out_h, out_w) elements, disjoint
  // from in, out and residual. run enqueues three kernels under `label`, on views validate accepted.
  void validate(const TensorView& in, const TensorView& out, const TensorView* residual, const TensorView& workspace,
                const std::string& label) const;
  void run(ocl::Runtime& rt, const TensorView& in, const TensorView& out, const TensorView* residual,
           const TensorView& workspace, const std::string& label);

  double flops(int out_h, int out_w) const { return Conv2d::flops(spec_, out_h, out_w); }  // the direct conv's
  std::size_t weight_bytes() const { return weight_bytes_; }
  // The same for a spec and tiles (default: the default tiles), without building the op.
  static std::size_t weight_bytes(const Conv2dSpec& spec, const WinogradTiles& tiles = {});

 private:
  struct Layout {
    int th = 0, twg = 0;          // tile rows of the map, 16-tile groups per row
    int chunk_th = 0, tp = 0;     // tile rows per chunk (a multiple of the dilation), its padded tile count
    int rs = 0, vps = 0, mps = 0;  // row stride, V and M plane strides (floats, odd multiples of 16)
    std::size_t v_floats = 0, m_floats = 0;
  };
  static Layout layout(const Conv2dSpec& s, int co, int out_h, int out_w, std::size_t budget_bytes);

  Conv2dSpec spec_;
  WinogradTiles tiles_;
  std::size_t workspace_budget_ = kWorkspaceBudget;
  WinogradTransforms transforms_ = WinogradTransforms::Vectors;
  int co_blocks_ = 0;
  cl::Buffer u_, bias_;
  std::size_t weight_bytes_ = 0;
  cl::Kernel input_, gemm_, output_;
};

}  // namespace psmnet::ops
