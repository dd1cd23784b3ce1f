#include "ops/deconv3d.hpp"
#include "ops/op_kind.hpp"
#include "ops/layer_specs.hpp"

#include "ops/conv3d.hpp"
#include "ops/validate.hpp"
#include "psmnet/error.hpp"

namespace psmnet::ops {

Deconv3d::Deconv3d(ocl::Runtime& rt, const Deconv3dSpec& spec, const std::vector<float>& weights,
                   const std::vector<float>& bias, const Deconv3dTiles* tiles)
    : spec_(spec), weights_(weights), bias_(bias), stream_(StreamStores::for_device(rt.info())) {
  if (spec.cin <= 0 || spec.cout <= 0)
    throw Error(ErrorCode::InvalidArgument, "Deconv3d: bad spec cin " + std::to_string(spec.cin) + ", cout " +
                                                std::to_string(spec.cout) + " (need cin, cout > 0)");
  const std::size_t nw = std::size_t(spec.cin) * spec.cout * 27;
  if (weights.size() != nw || bias.size() != std::size_t(spec.cout))
    throw Error(ErrorCode::InvalidArgument, "Deconv3d " + std::to_string(spec.cin) + "->" +
                                                std::to_string(spec.cout) + ": got " + std::to_string(weights.size()) +
                                                " weights and " + std::to_string(bias.size()) + " biases, expected " +
                                                std::to_string(nw) + " and " + std::to_string(spec.cout));
  set_tiles(rt, tiles ? *tiles : default_tiles(rt.info(), spec));
}

Deconv3dTiles Deconv3d::default_tiles(const ocl::DeviceInfo& device, const Deconv3dSpec& spec) {
  // Measured on PoCL's AVX-512 CPU device (a tile sweep; `psmnet-cl tune` times these candidates now): one float16 of output channels x 8
  // input positions = 16 outputs along W = 16 accumulators, ~218 GFLOP/s for 64->64 and 64->32; two
  // float16 x 4 positions measured the same, 4 x 2 and wider tiles slower. cout <= 16 uses one vector
  // of the narrowest width that covers it.
  Deconv3dTiles t;
  t.co = detail::default_tile_co(spec.cout);
  if (register_lanes(device) == 8 && t.co > 8) {
    // AVX2 (16 ymm registers): 8 channels x 8 outputs = 8 registers; the AVX-512 tile's 16 float16 are 32
    // there and spill. 256x512 on a Zen 3 (PoCL, interleaved medians of 3, the three hourglasses' layers):
    // 64->32 152 vs 186 ms against pocl-avx2's former 16 x 8 outputs, 64->64 33.5 vs 37.5 ms.
    t.co = 8;
    t.x = 4;
  }
  default_work_group(device, t.wg_x, t.wg_y);
  return t;
}

std::vector<Deconv3dTiles> Deconv3d::candidates(const ocl::DeviceInfo& device, const Deconv3dSpec& spec) {
  // 8 to 20 accumulator registers (2 outputs per input position; a co-16 vector is two registers on
  // AVX2): the range the tile sweeps on PSMNet's shapes found worth timing.
  return schema_candidates(schema(), default_tiles(device, spec), device.is_cpu, [&](const Deconv3dTiles& t) {
    const int registers = t.vectors * 2 * t.x * vector_registers(device, t.co);
    return channel_tile_tried(device, t.co, detail::default_tile_co(spec.cout)) && registers >= 8 && registers <= 20 &&
           tile_problem(device, t).empty();
  });
}

const TileSchema<Deconv3dTiles>& Deconv3d::schema() {
  static const TileSchema<Deconv3dTiles> s{
      {"co", "TCO", &Deconv3dTiles::co, {1, 2, 4, 8, 16}, {1, 2, 4, 8, 16}},
      {"vectors", "NV", &Deconv3dTiles::vectors, {1, 2, 3, 4}, {1, 2}},
      {"x", "TX", &Deconv3dTiles::x, {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16}, {2, 3, 4, 5, 6, 8}},
      {"wg_x", nullptr, &Deconv3dTiles::wg_x, work_group_sizes()},
      {"wg_y", nullptr, &Deconv3dTiles::wg_y, work_group_sizes()},
  };
  return s;
}

std::string Deconv3d::tile_problem(const ocl::DeviceInfo& device, Deconv3dTiles t) {
  default_work_group(device, t.wg_x, t.wg_y);  // no spec here: only the group may be left 0
  if (std::string why = ops::tile_problem(schema(), t); !why.empty()) return why;
  return work_group_problem(device, t.wg_x, t.wg_y);
}

void Deconv3d::set_tiles(ocl::Runtime& rt, const Deconv3dTiles& tiles) {
  const Deconv3dTiles t = with_defaults(schema(), tiles, default_tiles(rt.info(), spec_));
  if (std::string why = tile_problem(rt.info(), t); !why.empty())
    throw Error(ErrorCode::InvalidArgument, "Deconv3d: bad tiles " + tile_string(schema(), t) + ": " + why);
  tiles_ = t;
  const int g = t.co * t.vectors;
  // PyTorch order is [cin][cout][27]: output channel co is 27 floats apart, input channel ci cout * 27.
  wt_buf_ = rt.upload(detail::relayout_weights(weights_, spec_.cin, spec_.cout, g, 27, std::size_t(spec_.cout) * 27));
  bias_buf_ = rt.upload(detail::pad_bias(bias_, spec_.cout, g));
  kernels_.clear();
}

std::size_t Deconv3d::weight_bytes(const Deconv3dSpec& spec, const Deconv3dTiles& t) {
  const std::size_t g = std::size_t(t.co) * t.vectors;
  const std::size_t padded = (spec.cout + g - 1) / g * g;
  return (padded * spec.cin * 27 + padded) * sizeof(float);
}

cl::Kernel& Deconv3d::kernel(ocl::Runtime& rt, Storage storage) {
  // ReLU and the residual are kernel arguments: one program per tile, whatever the layer's epilogue.
  const std::string opts = tile_defines(schema(), tiles_).substr(1) + storage_define(storage) +
                           (spec_.out_storage == storage ? "" : spec_.out_storage == Storage::Float ? " -DOUT_FLOAT=1" : " -DOUT_HALF=1");
  auto it = kernels_.find(opts);
  if (it == kernels_.end()) it = kernels_.emplace(opts, rt.kernel("deconv3d", "deconv3d", opts)).first;
  return it->second;
}

void Deconv3d::validate(const TensorView& in, const TensorView& out, const TensorView* residual,
                        const std::string& label) const {
  check_view(label, "input", in);
  check_shape(label, "input", in, spec_.cin, in.d, in.h, in.w);
  check_storage(label, "input", in, spec_.storage);
  check_shape(label, "output", out, spec_.cout, 2 * in.d, 2 * in.h, 2 * in.w);
  if (residual) {
    check_shape(label, "residual", *residual, spec_.cout, 2 * in.d, 2 * in.h, 2 * in.w);
    check_residual(label, *residual, out);
    check_storage(label, "residual", *residual, spec_.out_storage);
  }
  check_disjoint(label, "input", in, "output", out);
  check_storage(label, "output", out, spec_.out_storage);
}

void Deconv3d::run(ocl::Runtime& rt, const TensorView& in, const TensorView& out, const TensorView* residual,
                   const std::string& label) {
  cl::Kernel& k = kernel(rt, in.storage);
  ocl::set_args(k, "deconv3d " + label, *in.buffer, cl_int(in.offset), wt_buf_, bias_buf_,
                residual ? *residual->buffer : *out.buffer, cl_int(residual ? residual->offset : 0), *out.buffer,
                cl_int(out.offset), cl_int(spec_.cin), cl_int(spec_.cout), cl_int(in.d), cl_int(in.h), cl_int(in.w),
                cl_int(spec_.relu ? 1 : 0), cl_int(residual ? 1 : 0), cl_int(stream_(out) ? 1 : 0));
  const int g = tiles_.co * tiles_.vectors, groups = (spec_.cout + g - 1) / g;
  detail::enqueue_3d(rt, k, (in.w + tiles_.x - 1) / tiles_.x, out.h, std::size_t(out.d) * groups, tiles_.wg_x,
                     tiles_.wg_y, label);
}

// --- its op kind ---------------------------------------------------------------------------------------

namespace {

struct Deconv3dOp : LayerOp {
  Deconv3d op;
  Deconv3dOp(ocl::Runtime& rt, const Deconv3dSpec& s, const FoldedLayer& f, const Deconv3dTiles& t)
      : op(rt, s, f.weights, f.bias, &t) {}
  void validate(const NodeIo& io) const override { op.validate(io.in(0), io.out(), io.second_input(), io.node.label); }
  void enqueue(ocl::Runtime& rt, const NodeIo& io) override {
    op.run(rt, io.in(0), io.out(), io.second_input(), io.node.label);
  }
  std::size_t weight_bytes() const override { return op.weight_bytes(); }
  void prepare(ocl::Runtime& rt) override { op.prepare(rt); }
};

struct Deconv3dKind : OpKind {
  Deconv3dKind() : OpKind(graph::OpType::Deconv3d) {}
  std::vector<long long> weight_shape(const graph::LayerSpec& l) const override { return {l.cin, l.cout, 3, 3, 3}; }
  int out_channel_axis() const override { return 1; }
  std::size_t weight_bytes(const ocl::DeviceInfo& d, const graph::LayerSpec& l) const override {
    return Deconv3d::weight_bytes(deconv3d_spec(l), Deconv3d::default_tiles(d, deconv3d_spec(l)));
  }
  std::unique_ptr<LayerOp> make_layer(ocl::Runtime& rt, const graph::LayerSpec& l, const FoldedLayer& f,
                                      const TileSource& src) const override {
    const Deconv3dSpec s = deconv3d_spec(l);
    const Deconv3dTiles t = pick_tiles(Deconv3d::schema(), Deconv3d::default_tiles(rt.info(), s), src,
                                       [&](const Deconv3dTiles& x) { return Deconv3d::tile_problem(rt.info(), x); });
    return std::make_unique<Deconv3dOp>(rt, s, f, t);
  }
  std::string tile_key(const graph::LayerSpec& l) const override { return "deconv3d " + io_string(l); }
  std::vector<nlohmann::json> tile_candidates(const ocl::DeviceInfo& d, const graph::LayerSpec& l) const override {
    return tiles_as_json(Deconv3d::schema(), Deconv3d::candidates(d, deconv3d_spec(l)));
  }
  double flops(const graph::Graph& g, const graph::Node& n) const override {  // useful FLOPs: per input voxel
    const graph::TensorInfo& i = g.tensors[n.inputs[0]];
    return Deconv3d::flops(deconv3d_spec(g.layers.at(n.layer)), i.d, i.h, i.w);
  }
  // Output row y gathers input rows ceil((y + p - k + 1) / s) .. floor((y + p) / s).
  std::optional<RowReach> row_reach(const graph::Graph& g, const graph::Node& n, int sc_in, int sc_out) const override {
    const graph::LayerSpec& s = g.layers.at(n.layer);
    return RowReach{(s.kernel - 1 - s.pad) * sc_out, s.pad * sc_out + sc_in - sc_out, false};
  }
};

}  // namespace

const OpKind& deconv3d_kind() {
  static const Deconv3dKind k;
  return k;
}

}  // namespace psmnet::ops
