#include "model/layer_ops.hpp"

#include <algorithm>
#include <iterator>
#include <optional>
#include <stdexcept>

#include "model/tile_cache.hpp"
#include "model/tile_candidates.hpp"
#include "ops/avg_pool.hpp"
#include "ops/conv2d_winograd.hpp"
#include "ops/conv3d.hpp"
#include "ops/conv3d_winograd.hpp"
#include "ops/cost_volume_split.hpp"
#include "ops/deconv3d.hpp"
#include "ops/disparity_regression.hpp"
#include "ops/preprocess.hpp"
#include "ops/upsample_bilinear.hpp"
#include "psmnet/error.hpp"

namespace psmnet::model {

using graph::Graph;
using graph::LayerSpec;
using graph::Node;
using graph::OpType;

ops::Conv2dSpec conv2d_spec(const LayerSpec& l) {
  ops::Conv2dSpec s;
  s.cin = l.cin, s.cout = l.cout, s.kernel = l.kernel, s.stride = l.stride;
  s.dilation = l.dilation, s.pad = l.pad, s.relu = l.relu;
  return s;
}

namespace {

ops::Conv3dSpec conv3d_spec(const LayerSpec& l) { return {l.cin, l.cout, l.stride, l.relu, l.storage, l.out_storage}; }
ops::Deconv3dSpec deconv3d_spec(const LayerSpec& l) { return {l.cin, l.cout, l.relu, l.storage, l.out_storage}; }

[[noreturn]] void refuse(const TileSource& src, const std::string& why) {
  if (src.cache_path.empty()) throw Error(ErrorCode::InvalidArgument, "tile of '" + src.key + "': " + why);
  // A shipped database entry (loader.cpp names it so) is only wrong for a device it was forced on.
  if (src.cache_path.rfind("tiles/database.json", 0) == 0)
    throw Error(ErrorCode::InvalidArgument, src.cache_path + ", layer '" + src.key + "': " + why +
                                                " (PSMNET_TILE_DATABASE=off gives the built-in tiles)");
  throw Error(ErrorCode::InvalidArgument, "tile cache '" + src.cache_path + "', layer '" + src.key + "': " + why +
                                              " (delete it or run 'psmnet-cl tune' again)");
}

// The default tile `t` with the source's fields read over it, checked by the op's rules.
template <typename Tiles, typename Problem>
Tiles pick_tiles(const ops::TileSchema<Tiles>& schema, Tiles t, const TileSource& src, Problem problem) {
  if (src.tiles)
    if (std::string why = tiles_from_json(schema, *src.tiles, t); !why.empty()) refuse(src, why);
  if (std::string why = problem(t); !why.empty()) refuse(src, why);
  return t;
}

template <typename Tiles>
std::vector<nlohmann::json> as_json(const ops::TileSchema<Tiles>& schema, const std::vector<Tiles>& v) {
  std::vector<nlohmann::json> out;
  for (const auto& t : v) out.push_back(tiles_to_json(schema, t));
  return out;
}

// --- the ops -------------------------------------------------------------------------------------------

struct PreprocessOp : LayerOp {
  ops::Preprocess op;
  explicit PreprocessOp(ocl::Runtime& rt) : op(rt) {}
  void validate(const NodeIo& io) const override {
    op.validate(io.images[io.node.param], io.graph.height, io.graph.width, io.out(), io.node.label);
  }
  void enqueue(ocl::Runtime& rt, const NodeIo& io) override {
    const Graph& g = io.graph;
    const int side = io.node.param;
    if (io.float_images)
      ops::Preprocess::upload_float_rgb(rt, io.float_images[side], io.float_row_stride, g.height, g.width, io.out());
    else
      op.run(rt, io.images[side], g.height, g.width, io.out(), io.node.label);
  }
};

struct Conv2dOp : LayerOp {
  ops::Conv2d op;
  Conv2dOp(ocl::Runtime& rt, const ops::Conv2dSpec& s, const FoldedLayer& f, const ops::Conv2dTiles& t)
      : op(rt, s, f.weights, f.bias, t) {}
  void validate(const NodeIo& io) const override { op.validate(io.in(0), io.out(), io.second_input(), io.node.label); }
  void enqueue(ocl::Runtime& rt, const NodeIo& io) override {
    op.run(rt, io.in(0), io.out(), io.second_input(), io.node.label);
  }
  std::size_t weight_bytes() const override { return op.weight_bytes(); }
};

struct WinogradOp : LayerOp {
  ops::Conv2dWinograd op;
  WinogradOp(ocl::Runtime& rt, const ops::Conv2dSpec& s, const FoldedLayer& f, const ops::WinogradTiles& t)
      : op(rt, s, f.weights, f.bias, t) {}
  void validate(const NodeIo& io) const override {
    op.validate(io.in(0), io.out(), io.second_input(), io.views.at(io.node.workspace), io.node.label);
  }
  void enqueue(ocl::Runtime& rt, const NodeIo& io) override {
    op.run(rt, io.in(0), io.out(), io.second_input(), io.views.at(io.node.workspace), io.node.label);
  }
  std::size_t weight_bytes() const override { return op.weight_bytes(); }
};

struct AvgPoolOp : LayerOp {
  ops::AvgPool2d op;
  AvgPoolOp(ocl::Runtime& rt, int k) : op(rt, k) {}
  void validate(const NodeIo& io) const override { op.validate(io.in(0), io.out(), io.node.label); }
  void enqueue(ocl::Runtime& rt, const NodeIo& io) override { op.run(rt, io.in(0), io.out(), io.node.label); }
};

struct UpsampleOp : LayerOp {
  ops::UpsampleBilinear op;
  UpsampleOp(ocl::Runtime& rt, bool align_corners) : op(rt, align_corners) {}
  void validate(const NodeIo& io) const override { op.validate(io.in(0), io.out(), io.node.label); }
  void enqueue(ocl::Runtime& rt, const NodeIo& io) override { op.run(rt, io.in(0), io.out(), io.node.label); }
};

struct Conv3dOp : LayerOp {
  ops::Conv3d op;
  bool cost_volume;
  // build_now false: the program is built at the first run instead (Conv3dWinogradOp's direct form, which
  // runs only at the sizes where the Winograd is not chosen: a first run builds one program less).
  Conv3dOp(ocl::Runtime& rt, const ops::Conv3dSpec& s, const FoldedLayer& f, const ops::Conv3dTiles& t, bool cv,
           bool build_now)
      : op(rt, s, f.weights, f.bias, &t), cost_volume(cv) {
    if (build_now) op.prepare(rt, cv);
  }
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
};

struct CostVolumeSplitOp : LayerOp {
  ops::CostVolumeSplit op;
  CostVolumeSplitOp(ocl::Runtime& rt, const ops::Conv3dSpec& s, const FoldedLayer& f, const ops::Conv2dTiles& t)
      : op(rt, s, f.weights, f.bias, t) {}
  void validate(const NodeIo& io) const override {
    op.validate(io.in(0), io.in(1), io.node.param, io.out(), io.views.at(io.node.workspace), io.node.label);
  }
  void enqueue(ocl::Runtime& rt, const NodeIo& io) override {
    op.run(rt, io.in(0), io.in(1), io.node.param, io.out(), io.views.at(io.node.workspace), io.node.label);
  }
  std::size_t weight_bytes() const override { return op.weight_bytes(); }
};

// A layer that runs as Winograd or direct, as each graph's node says (model::runs_winograd3d): it holds both,
// or on a GPU class, which never runs the 3D Winograd, the direct form alone (no Winograd weights or programs).
struct Conv3dWinogradOp : LayerOp {
  std::unique_ptr<ops::Conv3dWinograd> op;
  std::unique_ptr<LayerOp> direct;
  Conv3dWinogradOp(ocl::Runtime& rt, const ops::Conv3dSpec& s, const FoldedLayer& f, const ops::WinogradTiles& t,
                   std::unique_ptr<LayerOp> direct_form)
      : direct(std::move(direct_form)) {
    if (rt.info().is_cpu) op = std::make_unique<ops::Conv3dWinograd>(rt, s, f.weights, f.bias, 0, t);
  }
  void validate(const NodeIo& io) const override {
    if (io.node.type != OpType::Conv3dWinograd) return direct->validate(io);
    if (!op) throw Error(ErrorCode::InvalidArgument, io.node.label + ": the 3D Winograd does not run on a GPU-class device");
    op->validate(io.in(0), io.out(), io.second_input(), io.views.at(io.node.workspace), io.node.label);
  }
  void enqueue(ocl::Runtime& rt, const NodeIo& io) override {
    if (io.node.type != OpType::Conv3dWinograd) return direct->enqueue(rt, io);
    op->run(rt, io.in(0), io.out(), io.second_input(), io.views.at(io.node.workspace), io.node.label);
  }
  std::size_t weight_bytes() const override { return (op ? op->weight_bytes() : 0) + direct->weight_bytes(); }
};

struct Deconv3dOp : LayerOp {
  ops::Deconv3d op;
  Deconv3dOp(ocl::Runtime& rt, const ops::Deconv3dSpec& s, const FoldedLayer& f, const ops::Deconv3dTiles& t)
      : op(rt, s, f.weights, f.bias, &t) {
    op.prepare(rt);
  }
  void validate(const NodeIo& io) const override { op.validate(io.in(0), io.out(), io.second_input(), io.node.label); }
  void enqueue(ocl::Runtime& rt, const NodeIo& io) override {
    op.run(rt, io.in(0), io.out(), io.second_input(), io.node.label);
  }
  std::size_t weight_bytes() const override { return op.weight_bytes(); }
};

struct RegressionOp : LayerOp {
  ops::DisparityRegression op;
  RegressionOp(ocl::Runtime& rt, bool align_corners, const ops::RegressionTiles& t) : op(rt, align_corners, t) {}
  static ops::RegressionRows rows(const Graph& g) {  // a band's rows in the whole map; {} for a whole image
    if (g.band.global_rows4 == 0) return {};
    return {g.band.global_rows4, g.band.window_row0, g.band.out_row0 + g.top_pad, g.band.out_rows};
  }
  void validate(const NodeIo& io) const override {
    const Graph& g = io.graph;
    op.validate(io.in(0), io.node.param, g.top_pad, io.out(), g.confidence >= 0 ? &io.views[g.confidence] : nullptr,
                io.node.label, rows(g));
  }
  void enqueue(ocl::Runtime& rt, const NodeIo& io) override {
    const Graph& g = io.graph;
    op.run(rt, io.in(0), io.node.param, g.top_pad, io.out(), g.confidence >= 0 ? &io.views[g.confidence] : nullptr,
           io.node.label, rows(g));
  }
};

// --- tiles per op (defaults and tune candidates: model/tile_candidates) -------------------------------------

ops::RegressionTiles regression_tiles(const ocl::DeviceInfo& d, const TileSource& src) {
  return pick_tiles(ops::DisparityRegression::schema(), ops::DisparityRegression::resolve(d, {}), src,
                    [&](const ops::RegressionTiles& x) { return ops::DisparityRegression::tile_problem(d, x); });
}

std::string io_string(const LayerSpec& s) { return std::to_string(s.cin) + "->" + std::to_string(s.cout); }

// --- the table ---------------------------------------------------------------------------------------------

std::unique_ptr<LayerOp> make_conv2d(ocl::Runtime& rt, const LayerSpec& l, const FoldedLayer& f, const TileSource& src) {
  const ops::Conv2dSpec s = conv2d_spec(l);
  const ops::Conv2dTiles t = pick_tiles(ops::Conv2d::schema(), ops::Conv2d::resolve(rt.info(), s, {}), src,
                                        [&](const ops::Conv2dTiles& x) { return ops::Conv2d::tile_problem(rt.info(), x); });
  return std::make_unique<Conv2dOp>(rt, s, f, t);
}

std::unique_ptr<LayerOp> make_conv3d_op(ocl::Runtime& rt, const LayerSpec& l, const FoldedLayer& f,
                                        const TileSource& src, bool cv, bool build_now = true) {
  const ops::Conv3dSpec s = conv3d_spec(l);
  const ops::Conv3dTiles t = pick_tiles(ops::Conv3d::schema(), conv3d_default(rt.info(), s, cv), src,
                                        [&](const ops::Conv3dTiles& x) {
                                          if (cv && x.along_w) return std::string("the cost-volume conv has no along-W form");
                                          return ops::Conv3d::tile_problem(rt.info(), s, x);
                                        });
  return std::make_unique<Conv3dOp>(rt, s, f, t, cv, build_now);
}

// A 3D Winograd class's entry is the GEMM tile's fields and "winograd" (kAlgorithmField): the algorithm.
std::unique_ptr<LayerOp> make_conv3d_winograd(ocl::Runtime& rt, const LayerSpec& l, const FoldedLayer& f,
                                              const TileSource& src) {
  (void)winograd_choice(src);  // a bad value fails the load, whichever form a graph runs
  nlohmann::json gemm;
  TileSource gemm_src = src;
  if (src.tiles && src.tiles->is_object()) {
    gemm = *src.tiles;
    gemm.erase(kAlgorithmField);
    gemm_src.tiles = &gemm;
  }
  const ops::Conv3dSpec s = conv3d_spec(l);
  const ops::WinogradTiles t =
      pick_tiles(ops::Conv2dWinograd::schema(), ops::Conv3dWinograd::default_tiles(), gemm_src,
                 [&](const ops::WinogradTiles& x) {
                   if (x.co > 0 && l.cout % x.co != 0)  // the graph plans the workspace for cout channels
                     return "'co' is " + std::to_string(x.co) + ", which does not divide cout " + std::to_string(l.cout);
                   return ops::Conv2dWinograd::tile_problem(rt.info(), conv2d_spec(l), x);
                 });
  const LayerSpec d = direct_form(l);
  TileSource direct_src;
  direct_src.key = layer_tile_key(d);
  // A GPU class runs the direct form at every size: built now there, as any layer's program.
  return std::make_unique<Conv3dWinogradOp>(
      rt, s, f, t, make_conv3d_op(rt, d, f, src.direct ? *src.direct : direct_src, false, !rt.info().is_cpu));
}

double conv2d_flops(const Graph& g, const Node& n) {
  const LayerSpec& s = g.layers.at(n.layer);
  const graph::TensorInfo& o = g.tensors[n.output];
  return 2.0 * s.cin * s.kernel * s.kernel * s.cout * o.h * o.w;
}
double conv3d_flops(const Graph& g, const Node& n) {  // the cost-volume conv too: cin = 2C inputs per voxel
  const LayerSpec& s = g.layers.at(n.layer);
  const graph::TensorInfo& o = g.tensors[n.output];
  return 2.0 * s.cin * 27 * s.cout * o.d * o.h * o.w;
}
double deconv3d_flops(const Graph& g, const Node& n) {  // useful FLOPs: per input voxel
  const LayerSpec& s = g.layers.at(n.layer);
  const graph::TensorInfo& i = g.tensors[n.inputs[0]];
  return 2.0 * s.cin * s.cout * 27 * i.d * i.h * i.w;
}
double avgpool_flops(const Graph& g, const Node& n) {
  const graph::TensorInfo& i = g.tensors[n.inputs[0]];
  return double(i.c) * i.h * i.w;
}
double regression_flops(const Graph& g, const Node& n) {
  const graph::TensorInfo& o = g.tensors[n.output];
  return 4.0 * n.param * o.h * o.w;
}

std::vector<long long> conv2d_weight_shape(const LayerSpec& l) { return {l.cout, l.cin, l.kernel, l.kernel}; }
std::vector<long long> conv3d_weight_shape(const LayerSpec& l) { return {l.cout, l.cin, 3, 3, 3}; }
std::vector<long long> deconv3d_weight_shape(const LayerSpec& l) { return {l.cin, l.cout, 3, 3, 3}; }

const OpEntry kTable[] = {
    {OpType::Preprocess, nullptr,
     [](ocl::Runtime& rt, const Graph&, const Node&, const nlohmann::json&) -> std::unique_ptr<LayerOp> {
       return std::make_unique<PreprocessOp>(rt);
     },
     [](const Graph&, const Node&) { return std::string(); }, nullptr, nullptr, nullptr, nullptr, 0, nullptr, nullptr, nullptr},
    {OpType::Conv2d, make_conv2d, nullptr, nullptr,
     [](const ocl::DeviceInfo& d, const LayerSpec& l) {
       return ops::Conv2d::weight_bytes(conv2d_spec(l), ops::Conv2d::resolve(d, conv2d_spec(l), {}));
     },
     [](const LayerSpec& l) {
       return "conv2d " + io_string(l) + " k" + std::to_string(l.kernel) + " s" + std::to_string(l.stride) + " d" +
              std::to_string(l.dilation);
     },
     [](const ocl::DeviceInfo& d, const LayerSpec& l) {
       return as_json(ops::Conv2d::schema(), conv2d_candidates(d, conv2d_spec(l)));
     },
     nullptr, 0, conv2d_flops, conv2d_weight_shape, nullptr},
    {OpType::Conv2dWinograd,
     [](ocl::Runtime& rt, const LayerSpec& l, const FoldedLayer& f, const TileSource& src) -> std::unique_ptr<LayerOp> {
       const ops::Conv2dSpec s = conv2d_spec(l);
       const ops::WinogradTiles t =
           pick_tiles(ops::Conv2dWinograd::schema(), ops::Conv2dWinograd::default_tiles(), src,
                      [&](const ops::WinogradTiles& x) { return ops::Conv2dWinograd::tile_problem(rt.info(), s, x); });
       return std::make_unique<WinogradOp>(rt, s, f, t);
     },
     nullptr, nullptr,
     [](const ocl::DeviceInfo&, const LayerSpec& l) { return ops::Conv2dWinograd::weight_bytes(conv2d_spec(l)); },
     [](const LayerSpec& l) { return "winograd " + io_string(l) + " d" + std::to_string(l.dilation); },
     [](const ocl::DeviceInfo&, const LayerSpec& l) {
       return as_json(ops::Conv2dWinograd::schema(), winograd_gemm_candidates(l, ops::Conv2dWinograd::default_tiles()));
     },
     [](const LayerSpec& l, int oh, int ow) { return ops::Conv2dWinograd::workspace_floats(conv2d_spec(l), oh, ow); }, 0, conv2d_flops, conv2d_weight_shape, nullptr},
    {OpType::AvgPool, nullptr,
     [](ocl::Runtime& rt, const Graph&, const Node& n, const nlohmann::json&) -> std::unique_ptr<LayerOp> {
       return std::make_unique<AvgPoolOp>(rt, n.param);
     },
     [](const Graph&, const Node& n) { return std::to_string(n.param); }, nullptr, nullptr, nullptr, nullptr, 0, avgpool_flops, nullptr, nullptr},
    {OpType::Upsample, nullptr,
     [](ocl::Runtime& rt, const Graph& g, const Node&, const nlohmann::json&) -> std::unique_ptr<LayerOp> {
       return std::make_unique<UpsampleOp>(rt, g.align_corners);
     },
     [](const Graph& g, const Node&) { return std::to_string(int(g.align_corners)); }, nullptr, nullptr, nullptr,
     nullptr, 0, nullptr, nullptr, nullptr},
    {OpType::CostVolumeConv3d,
     [](ocl::Runtime& rt, const LayerSpec& l, const FoldedLayer& f, const TileSource& src) {
       return make_conv3d_op(rt, l, f, src, true);
     },
     nullptr, nullptr,
     [](const ocl::DeviceInfo& d, const LayerSpec& l) {
       return ops::Conv3d::weight_bytes(conv3d_spec(l), conv3d_default(d, conv3d_spec(l), true));
     },
     [](const LayerSpec& l) { return "costvolume " + io_string(l); },
     [](const ocl::DeviceInfo& d, const LayerSpec& l) {
       return as_json(ops::Conv3d::schema(), conv3d_candidates(d, conv3d_spec(l), true));
     },
     nullptr, 0, conv3d_flops, conv3d_weight_shape, nullptr},
    // Its tile is the register tile of its two 2D convs (a class of its own: they are C -> 3 x cout).
    {OpType::CostVolumeSplit,
     [](ocl::Runtime& rt, const LayerSpec& l, const FoldedLayer& f, const TileSource& src) -> std::unique_ptr<LayerOp> {
       const ops::Conv2dSpec s = ops::CostVolumeSplit::conv2d_spec(conv3d_spec(l));
       const ops::Conv2dTiles t = pick_tiles(ops::Conv2d::schema(), ops::Conv2d::resolve(rt.info(), s, {}), src,
                                             [&](const ops::Conv2dTiles& x) { return ops::Conv2d::tile_problem(rt.info(), x); });
       return std::make_unique<CostVolumeSplitOp>(rt, conv3d_spec(l), f, t);
     },
     nullptr, nullptr,
     [](const ocl::DeviceInfo& d, const LayerSpec& l) { return ops::CostVolumeSplit::weight_bytes(d, conv3d_spec(l)); },
     [](const LayerSpec& l) { return "costvolume_split " + io_string(l); },
     [](const ocl::DeviceInfo& d, const LayerSpec& l) {
       return as_json(ops::Conv2d::schema(), conv2d_candidates(d, ops::CostVolumeSplit::conv2d_spec(conv3d_spec(l))));
     },
     [](const LayerSpec& l, int oh, int ow) { return ops::CostVolumeSplit::workspace_floats(conv3d_spec(l), oh, ow); }, 0,
     conv3d_flops, conv3d_weight_shape, nullptr},
    {OpType::Conv3d,
     [](ocl::Runtime& rt, const LayerSpec& l, const FoldedLayer& f, const TileSource& src) {
       return make_conv3d_op(rt, l, f, src, false);
     },
     nullptr, nullptr,
     [](const ocl::DeviceInfo& d, const LayerSpec& l) {
       return ops::Conv3d::weight_bytes(conv3d_spec(l), conv3d_default(d, conv3d_spec(l), false));
     },
     [](const LayerSpec& l) { return "conv3d " + io_string(l) + " s" + std::to_string(l.stride); },
     [](const ocl::DeviceInfo& d, const LayerSpec& l) {
       return as_json(ops::Conv3d::schema(), conv3d_candidates(d, conv3d_spec(l), false));
     },
     nullptr, 0, conv3d_flops, conv3d_weight_shape, nullptr},
    {OpType::Conv3dWinograd, make_conv3d_winograd, nullptr, nullptr,
     [](const ocl::DeviceInfo& d, const LayerSpec& l) {  // both forms (the direct one alone on a GPU class)
       return (d.is_cpu ? ops::Conv3dWinograd::weight_bytes(conv3d_spec(l)) : 0) +
              ops::Conv3d::weight_bytes(conv3d_spec(l), conv3d_default(d, conv3d_spec(l), false));
     },
     [](const LayerSpec& l) { return "conv3d " + io_string(l) + " s" + std::to_string(l.stride) + " winograd"; },
     [](const ocl::DeviceInfo& d, const LayerSpec& l) {
       // Winograd with each GEMM tile, then the direct form (with its own class's tiles); a GPU class never
       // runs the 3D Winograd (GraphOptions::gpu_class): the direct form alone.
       std::vector<nlohmann::json> c;
       if (d.is_cpu) c = as_json(ops::Conv2dWinograd::schema(), winograd_gemm_candidates(l, ops::Conv3dWinograd::default_tiles()));
       for (nlohmann::json& t : c) t[kAlgorithmField] = true;
       c.push_back({{kAlgorithmField, false}});
       return c;
     },
     [](const LayerSpec& l, int oh, int ow) { return ops::Conv3dWinograd::workspace_floats(conv3d_spec(l), oh, ow); }, 0,
     conv3d_flops, conv3d_weight_shape, nullptr},
    {OpType::Deconv3d,
     [](ocl::Runtime& rt, const LayerSpec& l, const FoldedLayer& f, const TileSource& src) -> std::unique_ptr<LayerOp> {
       const ops::Deconv3dSpec s = deconv3d_spec(l);
       const ops::Deconv3dTiles t =
           pick_tiles(ops::Deconv3d::schema(), deconv3d_default(rt.info(), s), src,
                      [&](const ops::Deconv3dTiles& x) { return ops::Deconv3d::tile_problem(rt.info(), x); });
       return std::make_unique<Deconv3dOp>(rt, s, f, t);
     },
     nullptr, nullptr,
     [](const ocl::DeviceInfo& d, const LayerSpec& l) {
       return ops::Deconv3d::weight_bytes(deconv3d_spec(l), deconv3d_default(d, deconv3d_spec(l)));
     },
     [](const LayerSpec& l) { return "deconv3d " + io_string(l); },
     [](const ocl::DeviceInfo& d, const LayerSpec& l) {
       return as_json(ops::Deconv3d::schema(), deconv3d_candidates(d, deconv3d_spec(l)));
     },
     nullptr, 1, deconv3d_flops, deconv3d_weight_shape, nullptr},
    {OpType::Regression, nullptr,
     [](ocl::Runtime& rt, const Graph& g, const Node&, const nlohmann::json& tiles) -> std::unique_ptr<LayerOp> {
       TileSource src;
       src.tiles = &tiles, src.key = "regression";
       return std::make_unique<RegressionOp>(rt, g.align_corners, regression_tiles(rt.info(), src));
     },
     [](const Graph& g, const Node&) { return std::to_string(int(g.align_corners)); }, nullptr,
     [](const LayerSpec&) { return std::string("regression"); },
     [](const ocl::DeviceInfo& d, const LayerSpec&) {
       return as_json(ops::DisparityRegression::schema(), regression_candidates(d));
     },
     nullptr, 0, regression_flops, nullptr,
     [](const ocl::DeviceInfo& d, const TileSource& src) {
       return tiles_to_json(ops::DisparityRegression::schema(), regression_tiles(d, src));
     }},
};
static_assert(std::size(kTable) == graph::kOpTypeCount, "one op table entry per line of graph/op_list.hpp");

}  // namespace

const OpEntry& op_entry(OpType type) {
  for (const OpEntry& e : kTable)
    if (e.type == type) return e;
  throw std::logic_error(std::string("op table: no entry for ") + graph::op_name(type));
}

std::vector<long long> weight_shape(const LayerSpec& spec) { return op_entry(spec.type).weight_shape(spec); }

std::string layer_tile_key(const LayerSpec& spec) {
  const OpEntry& e = op_entry(spec.type);
  return e.tile_key ? e.tile_key(spec) : "";
}

LayerSpec direct_form(const LayerSpec& spec) {
  LayerSpec d = spec;
  d.type = OpType::Conv3d;
  d.winograd = false;
  return d;
}

std::optional<bool> winograd_choice(const TileSource& src) {
  if (!src.tiles || !src.tiles->is_object() || !src.tiles->contains(kAlgorithmField)) return std::nullopt;
  const nlohmann::json& v = src.tiles->at(kAlgorithmField);
  if (!v.is_boolean()) refuse(src, std::string("'") + kAlgorithmField + "' is " + v.dump() + " (allowed: true, false)");
  return v.get<bool>();
}

LayerSpec weightless_spec(OpType type) {
  LayerSpec s;
  s.type = type;
  return s;
}

LayerSpec node_spec(const Graph& g, const Node& n) { return n.layer.empty() ? weightless_spec(n.type) : g.layers.at(n.layer); }

std::vector<std::pair<int, int>> work_group_candidates(const ocl::DeviceInfo& device) {
  if (device.is_cpu) return {{4, 4}, {8, 1}, {8, 2}, {16, 1}, {2, 8}};
  return {{8, 8}, {16, 4}, {16, 8}, {32, 2}, {32, 4}};
}

}  // namespace psmnet::model
