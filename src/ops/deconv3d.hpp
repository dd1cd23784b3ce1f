// ConvTranspose3d, kernel 3, stride 2, padding 1, output_padding 1 (out = 2 * in per axis), computed as a
// gather by output parity (no zero insertion), with a fused bias + residual + ReLU epilogue.
// Kernels: kernels/deconv3d.cl. Enqueue only: nothing here waits for the device.
#pragma once
#include <cstddef>
#include <map>
#include <string>
#include <vector>

#include "cl/runtime.hpp"
#include "ops/stream_store.hpp"
#include "ops/tensor.hpp"
#include "ops/tile_schema.hpp"

namespace psmnet::ops {

struct Deconv3dSpec {
  int cin = 0, cout = 0;
  bool relu = false;
  Storage storage = Storage::Float, out_storage = Storage::Float;  // as Conv3dSpec's; weights and bias float
};

// A work-item's register tile (the kernel's -D options): `vectors` (1..4) vectors of `co` (1, 2, 4, 8, 16)
// output channels x 2 * `x` (x in 1..16) outputs along W, both x parities of x input positions.
// The fields and their -D options: Deconv3d::schema(). wg_x x wg_y: the work-group shape (0 = device default).
struct Deconv3dTiles {
  int co = 16;
  int vectors = 1;
  int x = 8;
  int wg_x = 0, wg_y = 0;
};

class Deconv3d {
 public:
  // weights [cin][cout][3][3][3] (PyTorch ConvTranspose3d order, BatchNorm folded per cout), bias [cout].
  // Throws InvalidArgument for a bad spec or wrongly sized weights/bias.
  // `tiles` (nullptr: default_tiles) is checked as set_tiles does; the weights are uploaded once.
  Deconv3d(ocl::Runtime& rt, const Deconv3dSpec& spec, const std::vector<float>& weights,
           const std::vector<float>& bias, const Deconv3dTiles* tiles = nullptr);

  const Deconv3dSpec& spec() const { return spec_; }

  // out = act(deconv(in) + bias [+ residual]), ReLU after the residual add. in: cin x D x H x W,
  // out and residual: cout x 2D x 2H x 2W. residual may be out itself.
  // validate throws InvalidArgument naming label unless the views fit (ops/validate.hpp); run only enqueues.
  void validate(const TensorView& in, const TensorView& out, const TensorView* residual, const std::string& label) const;
  void run(ocl::Runtime& rt, const TensorView& in, const TensorView& out, const TensorView* residual,
           const std::string& label);

  // Useful FLOPs: 2 * cin * cout * 27 per input voxel.
  static double flops(const Deconv3dSpec& s, int in_d, int in_h, int in_w) {
    return 2.0 * s.cin * s.cout * 27.0 * in_d * in_h * in_w;
  }
  double flops(int in_d, int in_h, int in_w) const { return flops(spec_, in_d, in_h, in_w); }
  // Device bytes of the re-laid (zero-padded to the channel tile) weights and bias.
  std::size_t weight_bytes() const { return weight_bytes(spec_, tiles_); }
  static std::size_t weight_bytes(const Deconv3dSpec& spec, const Deconv3dTiles& tiles);

  // The constructor picks tiles for the spec (default_tiles); set_tiles overrides them (tests, tuning)
  // and re-lays the weights out. Throws InvalidArgument for values outside the ranges above.
  static Deconv3dTiles default_tiles(const ocl::DeviceInfo& device, const Deconv3dSpec& spec);
  static const TileSchema<Deconv3dTiles>& schema();
  // What `tune` times: the default, then the schema's tries that fit.
  static std::vector<Deconv3dTiles> candidates(const ocl::DeviceInfo& device, const Deconv3dSpec& spec);
  // "" when this op can run `tiles` (wg 0 taken as the device default), else why not.
  static std::string tile_problem(const ocl::DeviceInfo& device, Deconv3dTiles tiles);
  void set_tiles(ocl::Runtime& rt, const Deconv3dTiles& tiles);
  const Deconv3dTiles& tiles() const { return tiles_; }
  // Which outputs run stores past the caches (ops/stream_store.hpp; the device's rule unless set: tests).
  void set_stream_stores(const StreamStores& s) { stream_ = s; }
  // Builds the program run enqueues for the spec's storage (a model's programs built when it is made).
  void prepare(ocl::Runtime& rt) { (void)kernel(rt, spec_.storage); }

 private:
  cl::Kernel& kernel(ocl::Runtime& rt, Storage storage);

  Deconv3dSpec spec_;
  std::vector<float> weights_;  // PyTorch order, kept so set_tiles can re-lay them out
  std::vector<float> bias_;
  Deconv3dTiles tiles_;
  StreamStores stream_;
  cl::Buffer wt_buf_, bias_buf_;
  std::map<std::string, cl::Kernel> kernels_;  // by build options
};

}  // namespace psmnet::ops
