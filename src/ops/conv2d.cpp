#include "ops/conv2d.hpp"
#include "ops/op_kind.hpp"
#include "ops/layer_specs.hpp"

#include <algorithm>
#include <climits>
#include <sstream>

#include "ops/validate.hpp"
#include "psmnet/error.hpp"

namespace psmnet::ops {

namespace {

std::string spec_string(const Conv2dSpec& s) {
  std::ostringstream o;
  o << "conv2d(cin=" << s.cin << ", cout=" << s.cout << ", kernel=" << s.kernel << ", stride=" << s.stride
    << ", dilation=" << s.dilation << ", pad=" << s.pad << ")";
  return o.str();
}

}  // namespace

Conv2dTiles Conv2d::default_tiles(const ocl::DeviceInfo& device, const Conv2dSpec& spec) {
  Conv2dTiles t;
  if (device.is_cpu) {
    // 32 channels (two float16 = two AVX-512 registers) x 8 pixels = 16 accumulators: each broadcast
    // input value feeds two FMAs and each weight vector eight, and the interior loop does not spill.
    // Fastest of co 16/32/64 x px 4..16 on PSMNet's shapes, measured on the 2-core Zen 5 under PoCL.
    t.co = std::min(32, pow2_ceil(spec.cout));
    t.px = 8;
    // A fixed work-group size (global sizes rounded up; the extra work-items exit at once): PoCL compiles
    // one work-group function per local size, so NullRange would recompile for every new map size, and
    // its own choice for sizes like 39 tiles is poor.
    t.wg_x = 8, t.wg_y = 1;
  } else {
    // GPUs: smaller per-work-item tile so more work-items are in flight (not tuned on hardware).
    t.co = std::min(16, pow2_ceil(spec.cout));
    t.px = 4;
    t.wg_x = 16, t.wg_y = 4;
    // A 1x1 conv has a ninth of a 3x3's work per output: one pixel and 4 channels per work-item, so the
    // pyramid pooling's small maps (12x39 x 32 at KITTI size) still give 4608 work-items.
    if (spec.kernel == 1) t.co = std::min(4, t.co), t.px = 1;
  }
  return t;
}

const TileSchema<Conv2dTiles>& Conv2d::schema() {
  static const TileSchema<Conv2dTiles> s{
      {"co", "CO_TILE", &Conv2dTiles::co, {1, 2, 4, 8, 16, 32}, {8, 16, 32}},
      {"px", "PX_TILE", &Conv2dTiles::px, {1,  2,  3,  4,  5,  6,  7,  8,  9,  10, 11, 12, 13, 14, 15, 16,
                                           17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30, 31, 32},
       {4, 8, 12, 16}, {1, 2, 4, 8}},
      {"wg_x", nullptr, &Conv2dTiles::wg_x, work_group_sizes()},
      {"wg_y", nullptr, &Conv2dTiles::wg_y, work_group_sizes()},
  };
  return s;
}

Conv2dTiles Conv2d::resolve(const ocl::DeviceInfo& device, const Conv2dSpec& spec, const Conv2dTiles& tiles) {
  return with_defaults(schema(), tiles, default_tiles(device, spec));
}

std::vector<Conv2dTiles> Conv2d::candidates(const ocl::DeviceInfo& device, const Conv2dSpec& spec) {
  // Channel tiles up to the layer's channels (a wider one only pads), at most two float16.
  const int co_max = std::min(32, pow2_ceil(spec.cout));
  return schema_candidates(schema(), resolve(device, spec, {}), device.is_cpu, [&](const Conv2dTiles& t) {
    return t.co <= co_max && tile_problem(device, t).empty();
  });
}

std::string Conv2d::tile_problem(const ocl::DeviceInfo& device, const Conv2dTiles& t) {
  if (std::string why = ops::tile_problem(schema(), t); !why.empty()) return why;
  return work_group_problem(device, t.wg_x, t.wg_y);
}

std::size_t Conv2d::weight_bytes(const Conv2dSpec& s, const Conv2dTiles& t) {
  const std::size_t padded = std::size_t((s.cout + t.co - 1) / t.co) * t.co;
  return (padded * s.cin * s.kernel * s.kernel + padded) * sizeof(float);
}

Conv2d::Conv2d(ocl::Runtime& rt, const Conv2dSpec& spec, const std::vector<float>& weights,
               const std::vector<float>& bias, const Conv2dTiles& tiles)
    : spec_(spec) {
  const Conv2dSpec& s = spec_;
  if (s.cin < 1 || s.cout < 1 || (s.kernel != 1 && s.kernel != 3) || s.stride < 1 || s.dilation < 1 || s.pad < 0)
    invalid(spec_string(s) + ": needs cin, cout >= 1, kernel 1 or 3, stride, dilation >= 1, pad >= 0");
  const std::size_t kk = std::size_t(s.kernel) * s.kernel;
  const std::size_t want_w = std::size_t(s.cout) * s.cin * kk;
  if (weights.size() != want_w)
    invalid(spec_string(s) + ": expected " + std::to_string(want_w) + " weights ([cout][cin][k][k]), got " +
            std::to_string(weights.size()));
  if (bias.size() != std::size_t(s.cout))
    invalid(spec_string(s) + ": expected " + std::to_string(s.cout) + " biases, got " + std::to_string(bias.size()));

  tiles_ = resolve(rt.info(), s, tiles);
  const int co = tiles_.co;
  if (std::string why = tile_problem(rt.info(), tiles_); !why.empty()) invalid(spec_string(s) + ": bad tile: " + why);

  co_blocks_ = (s.cout + co - 1) / co;
  const std::size_t padded_w = std::size_t(co_blocks_) * co * s.cin * kk;
  if (padded_w > std::size_t(INT_MAX)) invalid(spec_string(s) + ": too many weights for int indexing");

  // [cout][cin][ky][kx] -> [co_block][cin][ky][kx][co_tile], zero-padded past cout.
  std::vector<float> wt(padded_w, 0.0f);
  for (int o = 0; o < s.cout; ++o) {
    const int blk = o / co, lane = o % co;
    for (int i = 0; i < s.cin; ++i)
      for (std::size_t t = 0; t < kk; ++t)
        wt[((std::size_t(blk) * s.cin + i) * kk + t) * co + lane] = weights[(std::size_t(o) * s.cin + i) * kk + t];
  }
  std::vector<float> b(std::size_t(co_blocks_) * co, 0.0f);
  for (int o = 0; o < s.cout; ++o) b[o] = bias[o];
  weights_ = rt.upload(wt);
  bias_ = rt.upload(b);
  weight_bytes_ = (wt.size() + b.size()) * sizeof(float);

  std::ostringstream opts;
  opts << tile_defines(schema(), tiles_).substr(1) << " -DKSIZE=" << s.kernel << " -DDIL=" << s.dilation;
  if (s.kernel != 1) opts << " -DSTRIDE=" << s.stride;  // 1x1: the stride is an argument (kernels/conv2d.cl)
  kernel_ = rt.kernel("conv2d", "conv2d", opts.str());
  local_ = cl::NDRange(tiles_.wg_x, tiles_.wg_y, 1);
}

int Conv2d::out_size(const Conv2dSpec& s, int in) {
  const int span = in + 2 * s.pad - s.dilation * (s.kernel - 1) - 1;
  // PyTorch floors; C++ division truncates toward zero, so treat a negative span separately.
  if (span < 0) return 0;
  return span / s.stride + 1;
}

void Conv2d::validate(const Conv2dSpec& s, const TensorView& in, const TensorView& out, const TensorView* residual,
                      const std::string& label) {
  check_view(label, "input", in);
  check_shape(label, "input", in, s.cin, 1, in.h, in.w);
  const int ho = out_size(s, in.h), wo = out_size(s, in.w);
  if (ho < 1 || wo < 1) invalid(label + ": input " + in.shape_string() + " is smaller than the dilated kernel of " + spec_string(s));
  check_shape(label, "output", out, s.cout, 1, ho, wo);
  if (residual) {
    check_shape(label, "residual", *residual, s.cout, 1, ho, wo);
    check_residual(label, *residual, out);
  }
  check_disjoint(label, "output", out, "input", in);
  // The feature net stays float with fp16 storage: the 2D kernels have no half variant.
  check_storage(label, "input", in, Storage::Float);
  check_storage(label, "output", out, Storage::Float);
  if (residual) check_storage(label, "residual", *residual, Storage::Float);
}

double Conv2d::flops(const Conv2dSpec& s, int out_h, int out_w) {
  return 2.0 * s.cin * s.kernel * s.kernel * s.cout * double(out_h) * out_w;
}

std::size_t Conv2d::weight_bytes() const { return weight_bytes_; }

void Conv2d::run(ocl::Runtime& rt, const TensorView& in, const TensorView& out, const TensorView* residual,
                 const std::string& label) {
  const Conv2dSpec& s = spec_;
  const int ho = out.h, wo = out.w;
  const TensorView& res = residual ? *residual : out;  // unused (has_res = 0) without a residual
  ocl::set_args(kernel_, "conv2d " + label, *in.buffer, cl_int(in.offset), weights_, bias_, *out.buffer,
                cl_int(out.offset), *res.buffer, cl_int(res.offset), cl_int(residual ? 1 : 0), cl_int(s.cin),
                cl_int(s.cout), cl_int(in.h), cl_int(in.w), cl_int(ho), cl_int(wo), cl_int(s.pad),
                cl_int(s.relu ? 1 : 0), cl_int(s.stride));

  const std::size_t tiles_w = std::size_t((wo + tiles_.px - 1) / tiles_.px);
  rt.enqueue(kernel_, cl::NDRange(ocl::round_up(tiles_w, local_[0]), ocl::round_up(ho, local_[1]), co_blocks_), local_,
             label);
}

// --- its op kind ---------------------------------------------------------------------------------------

namespace {

struct Conv2dOp : LayerOp {
  Conv2d op;
  Conv2dOp(ocl::Runtime& rt, const Conv2dSpec& s, const FoldedLayer& f, const Conv2dTiles& t)
      : op(rt, s, f.weights, f.bias, t) {}
  void validate(const NodeIo& io) const override { op.validate(io.in(0), io.out(), io.second_input(), io.node.label); }
  void enqueue(ocl::Runtime& rt, const NodeIo& io) override {
    op.run(rt, io.in(0), io.out(), io.second_input(), io.node.label);
  }
  std::size_t weight_bytes() const override { return op.weight_bytes(); }
};

struct Conv2dKind : OpKind {
  Conv2dKind() : OpKind(graph::OpType::Conv2d) {}
  std::vector<long long> weight_shape(const graph::LayerSpec& l) const override { return {l.cout, l.cin, l.kernel, l.kernel}; }
  std::size_t weight_bytes(const ocl::DeviceInfo& d, const graph::LayerSpec& l) const override {
    return Conv2d::weight_bytes(conv2d_spec(l), Conv2d::resolve(d, conv2d_spec(l), {}));
  }
  std::unique_ptr<LayerOp> make_layer(ocl::Runtime& rt, const graph::LayerSpec& l, const FoldedLayer& f,
                                      const TileSource& src) const override {
    const Conv2dSpec s = conv2d_spec(l);
    const Conv2dTiles t = pick_tiles(Conv2d::schema(), Conv2d::resolve(rt.info(), s, {}), src,
                                     [&](const Conv2dTiles& x) { return Conv2d::tile_problem(rt.info(), x); });
    return std::make_unique<Conv2dOp>(rt, s, f, t);
  }
  std::string tile_key(const graph::LayerSpec& l) const override {
    return "conv2d " + io_string(l) + " k" + std::to_string(l.kernel) + " s" + std::to_string(l.stride) + " d" +
           std::to_string(l.dilation);
  }
  std::vector<nlohmann::json> tile_candidates(const ocl::DeviceInfo& d, const graph::LayerSpec& l) const override {
    return tiles_as_json(Conv2d::schema(), Conv2d::candidates(d, conv2d_spec(l)));
  }
  double flops(const graph::Graph& g, const graph::Node& n) const override {
    const graph::TensorInfo& o = g.tensors[n.output];
    return Conv2d::flops(conv2d_spec(g.layers.at(n.layer)), o.h, o.w);
  }
};

}  // namespace

const OpKind& conv2d_kind() {
  static const Conv2dKind k;
  return k;
}

}  // namespace psmnet::ops
