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
#include "ops/tile_schema.hpp"

namespace psmnet::ops {

struct Conv3dSpec {
  int cin = 0, cout = 0;
  int stride = 1;
  bool relu = false;
  // Of the input tensors, and of the output and residual (Half: fp16 storage's 3D part; kernels/storage.cl,
  // OUT_FLOAT and OUT_HALF for a mix). Weights and bias are float either way: half weights moved sh_full's
  // disparity by 0.142 px mean, 3.03 px max from the reference (float weights: 0.0230, 0.486).
  Storage storage = Storage::Float, out_storage = Storage::Float;
};

// A work-item's register tile (the kernels' -D options, Conv3d::schema()) and the work-group shape.
struct Conv3dTiles {
  // false: kernel conv3d, vectors over output channels: `vectors` (1..4) vectors of `co` (1, 2, 4, 8, 16)
  //        output channels x `w` (1..16) voxels along W.
  // true:  kernel conv3d_xvec (stride 1, no cost volume), `vectors` (1, 2) float16 along W x `rows` (1..8)
  //        output rows x `co` (1..4) output channels; for cout <= 4, where channel vectors would be mostly padding.
  int along_w = 0;  // 0 or 1
  int co = 16;
  int vectors = 1;
  int w = 8;
  int rows = 4;
  int planes = 1;  // along_w only: output planes (1..64) one work-item walks, so their inputs stay in cache
  int wg_x = 0, wg_y = 0;  // work-group shape over the first two NDRange axes; 0 = the device's default
  // Channel vectors, not the cost-volume form: input channels (1, 2, 4, ..., 32) the work-group takes in
  // step, a barrier after each, so that all but its first work-item read a chunk's weights from L1; 64:
  // 64 at a time (all of a PSMNet layer's), no barrier (kernels/conv3d.cl).
  int chunk = 0;
};

class Conv3d {
 public:
  // weights [cout][cin][3][3][3] (PyTorch order, BatchNorm folded), bias [cout].
  // Throws InvalidArgument for a bad spec or wrongly sized weights/bias.
  // `tiles` (nullptr: default_tiles) is checked as set_tiles does; the weights are uploaded once.
  Conv3d(ocl::Runtime& rt, const Conv3dSpec& spec, const std::vector<float>& weights, const std::vector<float>& bias,
         const Conv3dTiles* tiles = nullptr);

  const Conv3dSpec& spec() const { return spec_; }
  int out_size(int in) const { return (in + 2 - 3) / spec_.stride + 1; }

  // out = act(conv(in) + bias [+ residual]), ReLU after the residual add. in: cin x D x H x W,
  // out and residual: cout x out_size(D) x out_size(H) x out_size(W). residual may be out itself.
  // validate throws InvalidArgument naming label unless the views are so (ops/validate.hpp); run only
  // enqueues, on views validate accepted.
  void validate(const TensorView& in, const TensorView& out, const TensorView* residual, const std::string& label) const;
  void run(ocl::Runtime& rt, const TensorView& in, const TensorView& out, const TensorView* residual,
           const std::string& label);

  // The conv whose input is the cost volume, never materialised (stride must be 1, cin = 2 * C):
  //   cost[ci][d][y][x] = x >= d ? left[ci][y][x] : 0 (ci < C), x >= d ? right[ci - C][y][x - d] : 0 (ci >= C)
  // left/right: C x 1 x H x W; out: cout x disparities x H x W.
  void validate_cost_volume(const TensorView& left, const TensorView& right, int disparities, const TensorView& out,
                            const std::string& label) const;
  void run_cost_volume(ocl::Runtime& rt, const TensorView& left, const TensorView& right, int disparities,
                       const TensorView& out, const std::string& label);

  // 2 * cin * 27 * cout per output voxel: the direct conv's FLOPs, which every form of the layer is counted at.
  static double flops(const Conv3dSpec& s, int od, int oh, int ow) { return 2.0 * s.cin * 27.0 * s.cout * od * oh * ow; }
  double flops(int od, int oh, int ow) const { return flops(spec_, od, oh, ow); }
  // Device bytes of the re-laid (zero-padded to the channel tile) weights and bias.
  std::size_t weight_bytes() const { return weight_bytes(spec_, tiles_); }
  static std::size_t weight_bytes(const Conv3dSpec& spec, const Conv3dTiles& tiles);

  // The constructor picks tiles for the spec (default_tiles); set_tiles overrides them (tests, tuning)
  // and re-lays the weights out. Throws InvalidArgument for values outside the ranges above. The
  // cost-volume entry point always uses the channel-vector kernel: with along_w tiles it keeps a second
  // copy of the weights for it (made on first use).
  static Conv3dTiles default_tiles(const ocl::DeviceInfo& device, const Conv3dSpec& spec);
  // The channel-vector tile (no W-vector kernel): default_tiles' choice outside the 32 -> 1 heads, and the
  // cost-volume entry point's, which has no W-vector kernel.
  static Conv3dTiles channel_vector_tiles(const ocl::DeviceInfo& device, const Conv3dSpec& spec);
  static const TileSchema<Conv3dTiles>& schema();
  // What `tune` times for a layer: `def` (default_tiles, or channel_vector_tiles for the cost-volume entry
  // point), then the schema's tries of def's kernel that fit the spec.
  static std::vector<Conv3dTiles> candidates(const ocl::DeviceInfo& device, const Conv3dSpec& spec,
                                             const Conv3dTiles& def);
  // "" when this op can run `tiles` (0 fields taken as the defaults), else why not.
  static std::string tile_problem(const ocl::DeviceInfo& device, const Conv3dSpec& spec, Conv3dTiles tiles);
  void set_tiles(ocl::Runtime& rt, const Conv3dTiles& tiles);
  const Conv3dTiles& tiles() const { return tiles_; }
  // Builds the program run (cost_volume false) or run_cost_volume would enqueue, for the spec's storage,
  // so that a model's programs are built when it is made, not at its first inference.
  void prepare(ocl::Runtime& rt, bool cost_volume);

 private:
  cl::Kernel& kernel(ocl::Runtime& rt, const Conv3dTiles& t, bool cost_volume, Storage in, Storage out);
  void make_cost_volume_weights(ocl::Runtime& rt);  // cv_tiles_ and their weights, once
  void enqueue(ocl::Runtime& rt, const Conv3dTiles& t, const cl::Buffer& wt, const cl::Buffer& bias, bool cost_volume,
               const TensorView& in, const TensorView& in2, int id, int ih, int iw, const TensorView* residual,
               const TensorView& out, const std::string& label);

  Conv3dSpec spec_;
  std::vector<float> weights_;  // PyTorch order, kept so set_tiles can re-lay them out
  std::vector<float> bias_;
  Conv3dTiles tiles_;
  cl::Buffer wt_buf_, bias_buf_;
  Conv3dTiles cv_tiles_;               // run_cost_volume's tiles and weights when tiles_.along_w
  cl::Buffer cv_wt_buf_, cv_bias_buf_;
  std::map<std::string, cl::Kernel> kernels_;  // by kernel name + build options
};

// Work-group shape of Conv3d, Deconv3d and the split cost volume's kernels: 0 becomes the device class's
// default (CPU 4 x 4, GPU 8 x 8).
void default_work_group(const ocl::DeviceInfo& device, int& wg_x, int& wg_y);

namespace detail {

// The vector width for cout output channels: the smallest of 1, 2, 4, 8, 16 that covers cout (16 above).
int default_tile_co(int cout);

// [cout][cin][27] weights (`co_stride`/`ci_stride` floats apart) re-laid out as
// [ceil(cout / g)][kz][ky][cin][kx][g], zero-padded; bias padded the same way.
std::vector<float> relayout_weights(const std::vector<float>& w, int cin, int cout, int g, std::size_t co_stride,
                                    std::size_t ci_stride);
std::vector<float> pad_bias(const std::vector<float>& b, int cout, int g);

// Enqueues k over gx x gy x gz rounded up to a wg_x x wg_y x 1 work-group (extra work-items exit).
void enqueue_3d(ocl::Runtime& rt, const cl::Kernel& k, std::size_t gx, std::size_t gy, std::size_t gz, int wg_x,
                int wg_y, const std::string& label);

}  // namespace detail
}  // namespace psmnet::ops
