#include "ops/conv3d.hpp"
#include "ops/op_kind.hpp"
#include "ops/layer_specs.hpp"

#include <algorithm>
#include <climits>

#include "ops/validate.hpp"
#include "psmnet/error.hpp"

namespace psmnet::ops {

namespace detail {

int default_tile_co(int cout) {
  int t = 1;
  while (t < cout && t < 16) t *= 2;
  return t;
}

std::vector<float> relayout_weights(const std::vector<float>& w, int cin, int cout, int g, std::size_t co_stride,
                                    std::size_t ci_stride) {
  const int groups = (cout + g - 1) / g;
  std::vector<float> out(std::size_t(groups) * cin * 27 * g, 0.f);
  for (int co = 0; co < cout; ++co) {
    const std::size_t grp = co / g, l = co % g;
    for (int ci = 0; ci < cin; ++ci)
      for (int kzy = 0; kzy < 9; ++kzy)
        for (int kx = 0; kx < 3; ++kx)
          out[(((grp * 9 + kzy) * cin + ci) * 3 + kx) * g + l] = w[co * co_stride + ci * ci_stride + kzy * 3 + kx];
  }
  return out;
}

std::vector<float> pad_bias(const std::vector<float>& b, int cout, int g) {
  std::vector<float> out(std::size_t((cout + g - 1) / g) * g, 0.f);
  std::copy(b.begin(), b.begin() + cout, out.begin());
  return out;
}

void enqueue_3d(ocl::Runtime& rt, const cl::Kernel& k, std::size_t gx, std::size_t gy, std::size_t gz, int wg_x,
                int wg_y, const std::string& label) {
  rt.enqueue(k, cl::NDRange(ocl::round_up(gx, wg_x), ocl::round_up(gy, wg_y), gz), cl::NDRange(wg_x, wg_y, 1), label);
}

}  // namespace detail

Conv3d::Conv3d(ocl::Runtime& rt, const Conv3dSpec& spec, const std::vector<float>& weights,
               const std::vector<float>& bias, const Conv3dTiles* tiles)
    : spec_(spec), weights_(weights), bias_(bias) {
  if (spec.cin <= 0 || spec.cout <= 0 || (spec.stride != 1 && spec.stride != 2))
    throw Error(ErrorCode::InvalidArgument, "Conv3d: bad spec cin " + std::to_string(spec.cin) + ", cout " +
                                                std::to_string(spec.cout) + ", stride " + std::to_string(spec.stride) +
                                                " (need cin, cout > 0 and stride 1 or 2)");
  const std::size_t nw = std::size_t(spec.cout) * spec.cin * 27;
  if (weights.size() != nw || bias.size() != std::size_t(spec.cout))
    throw Error(ErrorCode::InvalidArgument, "Conv3d " + std::to_string(spec.cin) + "->" + std::to_string(spec.cout) +
                                                ": got " + std::to_string(weights.size()) + " weights and " +
                                                std::to_string(bias.size()) + " biases, expected " +
                                                std::to_string(nw) + " and " + std::to_string(spec.cout));
  set_tiles(rt, tiles ? *tiles : default_tiles(rt.info(), spec));
}

Conv3dTiles Conv3d::default_tiles(const ocl::DeviceInfo& device, const Conv3dSpec& spec) {
  // Measured on PoCL's AVX-512 CPU device (a tile sweep; `psmnet-cl tune` times these candidates now):
  // - stride 1: 2 float16 of output channels x 8 voxels along W = 16 accumulator registers; each broadcast
  //   input feeds 6 FMAs, each weight vector 8. 20+ accumulators spill and halve the speed.
  // - stride 2, cout > 32: 4 float16 x 4 voxels (stride 2 reuses each input along W less, so reuse it
  //   across more channels instead): ~220 vs ~180 GFLOP/s for 32->64 and 64->64.
  // - cout <= 4 at stride 1 (the 32->1 heads): the W-vector kernel, ~4x the scalar channel tile; each
  //   work-item walks 8 output planes so the input planes they share come from cache: 32->1 at 48x64x128
  //   9.6 ms vs 17.5 ms with one plane per work-item (4 planes 10.4, 16 10.5, all 48 12.2 ms). Two float16
  //   blocks along W x 2 rows (each broadcast weight feeds two FMAs, half the loads per FMA): on a shared
  //   host, interleaved medians, 15.1-28.0 ms vs 46.9-47.8 at 48x64x128 and 227-236 vs 269-337 ms at
  //   48x96x312 for one block x 4 rows (one block x 2 rows: no faster).
  // - otherwise one vector of the narrowest width covering cout.
  Conv3dTiles t;
  if (spec.cout <= 4 && spec.stride == 1) {
    t.along_w = true;
    t.co = spec.cout;
    t.vectors = 2;
    t.rows = 2;
    t.planes = 8;
    t.chunk = 64;  // not the along-W kernel's
    default_work_group(device, t.wg_x, t.wg_y);
    return t;
  }
  return channel_vector_tiles(device, spec);
}

Conv3dTiles Conv3d::channel_vector_tiles(const ocl::DeviceInfo& device, const Conv3dSpec& spec) {
  Conv3dTiles t;
  t.co = detail::default_tile_co(spec.cout);
  t.vectors = spec.cout <= 16 ? 1 : (spec.stride == 2 && spec.cout > 32 ? 4 : 2);
  t.w = t.vectors == 4 ? 4 : 8;
  t.chunk = 64;  // all of a PSMNet layer's input channels in one step (measured before chunks existed)
  if (register_lanes(device) == 8 && spec.cout > 16) {
    // AVX2 (16 ymm registers, a float16 is two), where the AVX-512 tiles' 16 and 32 registers spill. On a
    // Zen 3 (PoCL, 256x512, interleaved medians of 3, the layers of each class summed): stride 2 before
    // chunks, 2 float16 x 2 voxels (8 registers): 32->64 175 vs 209 ms, 64->64 39.5 vs 53.7 ms; stride 1,
    // 4 float8 x 3 voxels (12): the 32->32 and 64->64 layers run direct 1277 vs 1745 ms (2 float16 x 4) and
    // one 32->32 154 vs 442 ms against 2 float16 x 8.
    // Input channels 4 at a time with the work-group in step (chunk), so that all but its first work-item
    // read the weights from L1; then stride 2 reuses them best over 2 float8 x 4 voxels (8 registers):
    // the six stride-2 layers 158.7 vs 226.8 ms (5 rounds) against 2 float16 x 2 without chunks; stride 1
    // forced direct 1313 vs 1377 ms (3 rounds).
    t.chunk = 4;
    if (spec.stride == 2) {
      t.co = 8;
      t.vectors = 2;
      t.w = 4;
    } else {
      t.co = 8;
      t.vectors = 4;
      t.w = 3;
    }
  }
  default_work_group(device, t.wg_x, t.wg_y);
  return t;
}

std::vector<Conv3dTiles> Conv3d::candidates(const ocl::DeviceInfo& device, const Conv3dSpec& spec,
                                            const Conv3dTiles& def) {
  return schema_candidates(schema(), def, device.is_cpu, [&](const Conv3dTiles& t) {
    if (!tile_problem(device, spec, t).empty()) return false;
    // The along-W kernel has no `w` or `chunk`, its co is cout.
    if (t.along_w) return t.w == def.w && t.co == def.co && t.chunk == def.chunk;
    // Channel vectors (`rows` and `planes` are the along-W kernel's): 8 to 16 accumulator registers (a
    // co-16 vector is two on AVX2: vector_registers), the range the sweeps on PSMNet's shapes found worth
    // timing (fewer starve the FMA units, more spill), and no more than two blocks of padding channels.
    if (t.rows != def.rows || t.planes != def.planes || t.co * t.vectors > std::max(16, 2 * spec.cout)) return false;
    if (!channel_tile_tried(device, t.co, detail::default_tile_co(spec.cout))) return false;
    const int registers = t.vectors * t.w * vector_registers(device, t.co);
    return registers >= 8 && registers <= 16;
  });
}

const TileSchema<Conv3dTiles>& Conv3d::schema() {
  static const TileSchema<Conv3dTiles> s{
      {"along_w", "XVEC", &Conv3dTiles::along_w, {0, 1}},
      {"co", "TCO", &Conv3dTiles::co, {1, 2, 3, 4, 8, 16}, {1, 2, 4, 8, 16}},
      {"vectors", "NV", &Conv3dTiles::vectors, {1, 2, 3, 4}, {1, 2, 4}},
      {"w", "TW", &Conv3dTiles::w, {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16}, {2, 3, 4, 6, 8, 16}},
      {"rows", "TH", &Conv3dTiles::rows, {1, 2, 3, 4, 5, 6, 7, 8}, {2, 4, 8}},
      {"planes", "TZ", &Conv3dTiles::planes, {1,  2,  3,  4,  5,  6,  7,  8,  9,  10, 11, 12, 13, 14, 15, 16,
                                              17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30, 31, 32,
                                              33, 34, 35, 36, 37, 38, 39, 40, 41, 42, 43, 44, 45, 46, 47, 48,
                                              49, 50, 51, 52, 53, 54, 55, 56, 57, 58, 59, 60, 61, 62, 63, 64},
       {1, 4, 8, 16}},
      {"wg_x", nullptr, &Conv3dTiles::wg_x, work_group_sizes()},
      {"wg_y", nullptr, &Conv3dTiles::wg_y, work_group_sizes()},
      {"chunk", "CCH", &Conv3dTiles::chunk, {1, 2, 4, 8, 16, 32, 64}, {4, 64}, {64}},  // a GPU: not measured
  };
  return s;
}

void default_work_group(const ocl::DeviceInfo& device, int& wg_x, int& wg_y) {
  // As Runtime::enqueue_fixed's 3D shape.
  if (wg_x <= 0) wg_x = device.is_cpu ? 4 : 8;
  if (wg_y <= 0) wg_y = device.is_cpu ? 4 : 8;
}

std::string Conv3d::tile_problem(const ocl::DeviceInfo& device, const Conv3dSpec& spec, Conv3dTiles t) {
  t = with_defaults(schema(), t, default_tiles(device, spec));
  if (std::string why = ops::tile_problem(schema(), t); !why.empty()) return why;
  if (t.along_w ? t.co > 4 : t.co == 3) return "'co' is " + std::to_string(t.co) + " (along W: 1..4, else 1, 2, 4, 8, 16)";
  if (t.along_w && spec.stride != 1) return "along W needs stride 1";
  if (t.along_w && t.vectors > 2) return "'vectors' is " + std::to_string(t.vectors) + " (along W: 1 or 2 float16 blocks)";
  return work_group_problem(device, t.wg_x, t.wg_y);
}

void Conv3d::set_tiles(ocl::Runtime& rt, const Conv3dTiles& tiles) {
  const Conv3dTiles t = with_defaults(schema(), tiles, default_tiles(rt.info(), spec_));
  if (std::string why = tile_problem(rt.info(), spec_, t); !why.empty())
    throw Error(ErrorCode::InvalidArgument, "Conv3d: bad tiles " + tile_string(schema(), t) + ": " + why);
  tiles_ = t;
  const int g = t.along_w ? t.co : t.co * t.vectors;
  wt_buf_ = rt.upload(detail::relayout_weights(weights_, spec_.cin, spec_.cout, g, std::size_t(spec_.cin) * 27, 27));
  bias_buf_ = rt.upload(detail::pad_bias(bias_, spec_.cout, g));
  cv_wt_buf_ = cv_bias_buf_ = cl::Buffer();
  kernels_.clear();
}

std::size_t Conv3d::weight_bytes(const Conv3dSpec& spec, const Conv3dTiles& t) {
  const std::size_t g = t.along_w ? t.co : t.co * t.vectors;
  const std::size_t padded = (spec.cout + g - 1) / g * g;
  return (padded * spec.cin * 27 + padded) * sizeof(float);
}

cl::Kernel& Conv3d::kernel(ocl::Runtime& rt, const Conv3dTiles& t, bool cost_volume, Storage in, Storage out) {
  const char* name = t.along_w ? "conv3d_xvec" : "conv3d";
  const std::string opts = tile_defines(schema(), t).substr(1) + " -DSTRIDE=" + std::to_string(spec_.stride) +
                           " -DCOST_VOLUME=" + (cost_volume ? "1" : "0") + storage_define(in) +
                           (out == in ? "" : out == Storage::Float ? " -DOUT_FLOAT=1" : " -DOUT_HALF=1");
  const std::string key = std::string(name) + " " + opts;
  auto it = kernels_.find(key);
  if (it == kernels_.end()) it = kernels_.emplace(key, rt.kernel("conv3d", name, opts)).first;
  return it->second;
}

void Conv3d::prepare(ocl::Runtime& rt, bool cost_volume) {
  if (cost_volume && tiles_.along_w) make_cost_volume_weights(rt);
  (void)kernel(rt, cost_volume && tiles_.along_w ? cv_tiles_ : tiles_, cost_volume, spec_.storage, spec_.out_storage);
}

void Conv3d::make_cost_volume_weights(ocl::Runtime& rt) {
  if (cv_wt_buf_()) return;
  cv_tiles_ = channel_vector_tiles(rt.info(), spec_);
  const int g = cv_tiles_.co * cv_tiles_.vectors;
  cv_wt_buf_ = rt.upload(detail::relayout_weights(weights_, spec_.cin, spec_.cout, g, std::size_t(spec_.cin) * 27, 27));
  cv_bias_buf_ = rt.upload(detail::pad_bias(bias_, spec_.cout, g));
}

void Conv3d::enqueue(ocl::Runtime& rt, const Conv3dTiles& t, const cl::Buffer& wt, const cl::Buffer& bias,
                     bool cost_volume, const TensorView& in, const TensorView& in2, int id, int ih, int iw,
                     const TensorView* residual, const TensorView& out, const std::string& label) {
  cl::Kernel& k = kernel(rt, t, cost_volume, in.storage, out.storage);
  ocl::set_args(k, "conv3d " + label, *in.buffer, cl_int(in.offset), *in2.buffer, cl_int(in2.offset), wt, bias,
                residual ? *residual->buffer : *out.buffer, cl_int(residual ? residual->offset : 0), *out.buffer,
                cl_int(out.offset), cl_int(spec_.cin), cl_int(spec_.cout), cl_int(id), cl_int(ih), cl_int(iw),
                cl_int(out.d), cl_int(out.h), cl_int(out.w), cl_int(spec_.relu ? 1 : 0), cl_int(residual ? 1 : 0));
  if (t.along_w) {
    const std::size_t groups = (spec_.cout + t.co - 1) / t.co;
    const std::size_t zchunks = (out.d + t.planes - 1) / t.planes;
    const int xs = 16 * t.vectors;  // outputs along W per work-item
    detail::enqueue_3d(rt, k, (out.w + xs - 1) / xs, (out.h + t.rows - 1) / t.rows, zchunks * groups, t.wg_x, t.wg_y, label);
  } else {
    const std::size_t g = t.co * t.vectors, groups = (spec_.cout + g - 1) / g;
    detail::enqueue_3d(rt, k, (out.w + t.w - 1) / t.w, out.h, out.d * groups, t.wg_x, t.wg_y, label);
  }
}

void Conv3d::validate(const TensorView& in, const TensorView& out, const TensorView* residual,
                      const std::string& label) const {
  check_view(label, "input", in);
  const int od = out_size(in.d), oh = out_size(in.h), ow = out_size(in.w);
  check_shape(label, "input", in, spec_.cin, in.d, in.h, in.w);
  check_storage(label, "input", in, spec_.storage);
  check_shape(label, "output", out, spec_.cout, od, oh, ow);
  if (residual) {
    check_shape(label, "residual", *residual, spec_.cout, od, oh, ow);
    check_residual(label, *residual, out);
    check_storage(label, "residual", *residual, spec_.out_storage);
  }
  check_disjoint(label, "input", in, "output", out);
  check_storage(label, "output", out, spec_.out_storage);
}

void Conv3d::run(ocl::Runtime& rt, const TensorView& in, const TensorView& out, const TensorView* residual,
                 const std::string& label) {
  enqueue(rt, tiles_, wt_buf_, bias_buf_, false, in, in, in.d, in.h, in.w, residual, out, label);
}

void Conv3d::validate_cost_volume(const TensorView& left, const TensorView& right, int disparities,
                                  const TensorView& out, const std::string& label) const {
  if (spec_.stride != 1 || spec_.cin % 2 != 0)
    invalid(label + ": the cost-volume conv needs stride 1 and an even cin, got stride " + std::to_string(spec_.stride) +
            ", cin " + std::to_string(spec_.cin));
  check_view(label, "left features", left);
  if (disparities < 1)
    invalid(label + ": cost volume of " + std::to_string(disparities) + " disparities over " + left.shape_string() +
            " features is empty");
  const int c = spec_.cin / 2;
  check_shape(label, "left features", left, c, 1, left.h, left.w);
  check_shape(label, "right features", right, c, 1, left.h, left.w);
  check_storage(label, "left features", left, spec_.storage);
  check_storage(label, "right features", right, spec_.storage);
  check_storage(label, "output", out, spec_.out_storage);
  check_shape(label, "output", out, spec_.cout, disparities, left.h, left.w);
  check_int_range(label, double(spec_.cin) * disparities * left.h * left.w);
  check_disjoint(label, "left features", left, "output", out);
  check_disjoint(label, "right features", right, "output", out);
}

void Conv3d::run_cost_volume(ocl::Runtime& rt, const TensorView& left, const TensorView& right, int disparities,
                             const TensorView& out, const std::string& label) {
  if (!tiles_.along_w) {
    enqueue(rt, tiles_, wt_buf_, bias_buf_, true, left, right, disparities, left.h, left.w, nullptr, out, label);
    return;
  }
  // The W-vector kernel has no cost-volume variant: use the channel-vector one with its own weight layout.
  make_cost_volume_weights(rt);
  enqueue(rt, cv_tiles_, cv_wt_buf_, cv_bias_buf_, true, left, right, disparities, left.h, left.w, nullptr, out, label);
}

// --- its op kind ---------------------------------------------------------------------------------------

namespace {

// A conv3d layer, or the cost-volume conv (its input the volume of two feature maps, never materialised).
struct Conv3dOp : LayerOp {
  Conv3d op;
  bool cost_volume;
  Conv3dOp(ocl::Runtime& rt, const Conv3dSpec& s, const FoldedLayer& f, const Conv3dTiles& t, bool cv)
      : op(rt, s, f.weights, f.bias, &t), cost_volume(cv) {}
  void validate(const NodeIo& io) const override {
    if (cost_volume)
      op.validate_cost_volume(io.in(0), io.in(1), io.node.param, io.out(), io.node.label);
    else
      op.validate(io.in(0), io.out(), io.second_input(), io.node.label);
  }
  void enqueue(ocl::Runtime& rt, const NodeIo& io) override {
    if (cost_volume)
      op.run_cost_volume(rt, io.in(0), io.in(1), io.node.param, io.out(), io.node.label);
    else
      op.run(rt, io.in(0), io.out(), io.second_input(), io.node.label);
  }
  std::size_t weight_bytes() const override { return op.weight_bytes(); }
  void prepare(ocl::Runtime& rt) override { op.prepare(rt, cost_volume); }
};

struct Conv3dKind : OpKind {
  const bool cost_volume;
  Conv3dKind(graph::OpType type, bool cv) : OpKind(type), cost_volume(cv) {}
  Conv3dTiles default_for(const ocl::DeviceInfo& d, const Conv3dSpec& s) const {
    return cost_volume ? Conv3d::channel_vector_tiles(d, s) : Conv3d::default_tiles(d, s);
  }
  std::vector<long long> weight_shape(const graph::LayerSpec& l) const override { return {l.cout, l.cin, 3, 3, 3}; }
  std::size_t weight_bytes(const ocl::DeviceInfo& d, const graph::LayerSpec& l) const override {
    return Conv3d::weight_bytes(conv3d_spec(l), default_for(d, conv3d_spec(l)));
  }
  std::unique_ptr<LayerOp> make_layer(ocl::Runtime& rt, const graph::LayerSpec& l, const FoldedLayer& f,
                                      const TileSource& src) const override {
    const Conv3dSpec s = conv3d_spec(l);
    const Conv3dTiles t = pick_tiles(Conv3d::schema(), default_for(rt.info(), s), src,
                                     [&](const Conv3dTiles& x) {
                                       if (cost_volume && x.along_w) return std::string("the cost-volume conv has no along-W form");
                                       return Conv3d::tile_problem(rt.info(), s, x);
                                     });
    return std::make_unique<Conv3dOp>(rt, s, f, t, cost_volume);
  }
  std::string tile_key(const graph::LayerSpec& l) const override {
    return cost_volume ? "costvolume " + io_string(l) : "conv3d " + io_string(l) + " s" + std::to_string(l.stride);
  }
  std::vector<nlohmann::json> tile_candidates(const ocl::DeviceInfo& d, const graph::LayerSpec& l) const override {
    const Conv3dSpec s = conv3d_spec(l);
    return tiles_as_json(Conv3d::schema(), Conv3d::candidates(d, s, default_for(d, s)));
  }
  double flops(const graph::Graph& g, const graph::Node& n) const override {  // cost volume: cin = 2C per voxel
    const graph::TensorInfo& o = g.tensors[n.output];
    return Conv3d::flops(conv3d_spec(g.layers.at(n.layer)), o.d, o.h, o.w);
  }
  std::optional<RowReach> row_reach(const graph::Graph& g, const graph::Node& n, int sc_in, int sc_out) const override {
    return conv_row_reach(g.layers.at(n.layer), sc_in, sc_out);
  }
  bool makes_cost_volume() const override { return cost_volume; }
};

}  // namespace

const OpKind& conv3d_kind() {
  static const Conv3dKind k(graph::OpType::Conv3d, false);
  return k;
}

const OpKind& cost_volume_conv3d_kind() {
  static const Conv3dKind k(graph::OpType::CostVolumeConv3d, true);
  return k;
}

}  // namespace psmnet::ops
