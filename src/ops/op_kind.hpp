// The op table: for every graph::OpType one OpKind, the class that says all the engine needs of that op
// (how to make it from a layer's folded weights and a tile, or from a node; its weight shape and bytes,
// its tile class and the tiles `tune` tries, its workspace, FLOPs and reach in rows; which forms it has).
// Each op's kind is in its op file (ops/<op>.cpp, beside the host class that enqueues its kernel) and is
// registered by its line in graph/op_list.hpp. The loader, plan cache, executor, planner, `tune` and the
// band planner ask the kind; none of them names an op.
//
// Forms: an op may have other algorithms for the same layer (the 2D and 3D Winograd convs, the split cost
// volume). Each form is an OpType of its own whose kind names the op it is a form of (form_of) and says,
// from the layer alone (use), whether a layer of that op never runs it, runs it instead, or may run it per
// size; a per-size form is then chosen per graph (chosen, or the tuned choice its class's tile entry
// holds under choice_field). A layer's LayerSpec::forms lists what it may run; each node names the form it runs.
#pragma once
#include <cstddef>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "cl/runtime.hpp"
#include "graph/graph.hpp"
#include "ops/tensor.hpp"
#include "ops/tile_schema.hpp"

namespace psmnet::ops {

// A layer's weights from the checkpoint, BatchNorm folded in (model/weights).
struct FoldedLayer {
  std::vector<float> weights;  // PyTorch layout of the layer's weight tensor, BatchNorm scale applied
  std::vector<float> bias;     // [cout]; zeros for convs without BatchNorm
};

// What one node's op reads and writes in one inference.
struct NodeIo {
  const graph::Graph& graph;
  const graph::Node& node;
  const std::vector<TensorView>& views;  // every tensor of the graph, bound to the plan's arena
  const cl::Buffer* images = nullptr;    // [2]: the raw 8-bit BGR images (left, right)
  // [2]: float RGB images (h rows of w x 3 floats, row_stride apart) instead of the 8-bit ones, or nullptr
  const float* const* float_images = nullptr;
  std::size_t float_row_stride = 0;

  const TensorView& in(std::size_t i) const { return views[node.inputs.at(i)]; }
  const TensorView& out() const { return views[node.output]; }
  const TensorView* second_input() const { return node.inputs.size() > 1 ? &views[node.inputs[1]] : nullptr; }
  const TensorView& workspace() const { return views.at(node.workspace); }
};

// A made op: a layer's (with its weights) or a weightless node's.
class LayerOp {
 public:
  virtual ~LayerOp() = default;
  // The op's shape and view checks on the node's bound views (InvalidArgument naming the node's label);
  // the plan cache calls it once per node when it makes a plan, so enqueue only sets arguments and enqueues.
  virtual void validate(const NodeIo& io) const = 0;
  virtual void enqueue(ocl::Runtime& rt, const NodeIo& io) = 0;
  virtual std::size_t weight_bytes() const { return 0; }
  // Builds its programs now (the loader's call; otherwise they are built at the first enqueue).
  virtual void prepare(ocl::Runtime&) {}
};

// Where a tile comes from, so that a tile the op refuses is blamed on the right thing.
struct TileSource {
  const nlohmann::json* tiles = nullptr;  // nullptr: the op's defaults
  std::string cache_path;                 // "" when the tiles are not from a cache file (tune's candidates)
  std::string key;                        // the layer class
};

// InvalidArgument naming the source (the cache file and class, the shipped database entry, or a candidate).
[[noreturn]] void refuse_tile(const TileSource& src, const std::string& why);

// The default tile `t` with the source's fields read over it, checked by the op's rules (problem(t): "" = fine).
template <typename Tiles, typename Problem>
Tiles pick_tiles(const TileSchema<Tiles>& schema, Tiles t, const TileSource& src, Problem problem) {
  if (src.tiles)
    if (std::string why = tiles_from_json(schema, *src.tiles, t); !why.empty()) refuse_tile(src, why);
  if (std::string why = problem(t); !why.empty()) refuse_tile(src, why);
  return t;
}

template <typename Tiles>
std::vector<nlohmann::json> tiles_as_json(const TileSchema<Tiles>& schema, const std::vector<Tiles>& v) {
  std::vector<nlohmann::json> out;
  for (const auto& t : v) out.push_back(tiles_to_json(schema, t));
  return out;
}

// How a layer built as one op may use another form of it (OpKind::use).
enum class FormUse {
  Never,    // not for this layer
  Instead,  // the layer runs this form only
  PerSize,  // the layer holds both and each graph picks (OpKind::chosen, or the tuned choice)
};

// Rows a node's output row reaches in its input beyond the rows under it (model/bands: the halo), in rows
// of the 1/4-resolution map. last: the node ends the banded part, one more row on either side.
struct RowReach {
  int above = 0, below = 0;
  bool last = false;
};

class OpKind {
 public:
  explicit OpKind(graph::OpType type) : type_(type) {}
  virtual ~OpKind() = default;
  OpKind(const OpKind&) = delete;
  OpKind& operator=(const OpKind&) = delete;
  graph::OpType type() const { return type_; }

  // --- ops with weights (a graph::LayerSpec of this op; its forms share the weights) ---
  // The PyTorch shape of the layer's weight tensor ({}: an op without weights).
  virtual std::vector<long long> weight_shape(const graph::LayerSpec&) const { return {}; }
  // Axis of the output channel in that weight (1 for transposed convs): where BatchNorm folds in.
  virtual int out_channel_axis() const { return 0; }
  // Device bytes of the layer's weights in this form with the device's default tiles (plan_memory).
  virtual std::size_t weight_bytes(const ocl::DeviceInfo&, const graph::LayerSpec&) const { return 0; }
  // Made once per layer at load. Throws InvalidArgument naming the source for a tile the op refuses; a
  // kernel that fails to build stays Error(OpenCL).
  virtual std::unique_ptr<LayerOp> make_layer(ocl::Runtime& rt, const graph::LayerSpec& spec, const FoldedLayer& weights,
                                              const TileSource& tiles) const;

  // --- ops without weights: made per distinct instance_key (one kernel build per variant) ---
  virtual std::string instance_key(const graph::Graph&, const graph::Node&) const { return ""; }
  // tiles: node_tiles' result (an empty object for ops that are not tunable).
  virtual std::unique_ptr<LayerOp> make_node(ocl::Runtime& rt, const graph::Graph& g, const graph::Node& n,
                                             const nlohmann::json& tiles) const;
  // Tunable ops without weights (one tile class whatever the node): the source's tile over the device
  // default, checked (refused as make_layer refuses), as JSON for make_node; null when not tunable.
  virtual nlohmann::json node_tiles(const ocl::DeviceInfo&, const TileSource&) const { return nullptr; }

  // --- tiles ---
  // The tile class ("" when not tunable): layers with the same key share tuned tiles. Ops without weights
  // are asked with a spec holding only their type.
  virtual std::string tile_key(const graph::LayerSpec&) const { return ""; }
  // The tiles `tune` tries (the device default first), as the tile cache holds them.
  virtual std::vector<nlohmann::json> tile_candidates(const ocl::DeviceInfo&, const graph::LayerSpec&) const { return {}; }

  // --- per graph ---
  // Whether a node of this op has a scratch tensor (alive during the node only), and its floats on a
  // device of compute_units (GraphOptions::compute_units: an op may split its work by them).
  virtual bool needs_workspace() const { return false; }
  virtual std::size_t workspace_floats(const graph::LayerSpec&, int /*out_h*/, int /*out_w*/,
                                       unsigned /*compute_units*/) const {
    return 0;
  }
  // What a form computes is its op's, so by default a form answers these three as the op it is a form of
  // (form_of) does, and an op as having none.
  // The node's FLOPs in its graph (multiply-add = 2; every form is counted at its op's, the direct conv's).
  virtual double flops(const graph::Graph& g, const graph::Node& n) const;
  // The FLOPs the form performs (multiply-add = 2): flops for a direct form; a Winograd form's GEMM, about
  // a quarter (its transforms, a few percent of that, are not counted). Against the FMA peak this says how
  // busy the device is, where flops says how fast the layer runs.
  virtual double performed_flops(const graph::Graph& g, const graph::Node& n) const { return flops(g, n); }
  // The kernel function that performs them where the op launches several ("": all of the op's launches),
  // so that bench can say how busy that kernel keeps the FMA units apart from the form's other kernels.
  virtual const char* performed_kernel() const { return ""; }
  // The band planner's reach (nullopt: the op cannot be part of a banded run). sc_in, sc_out: rows of the
  // 1/4-resolution map per row of the input and of the output.
  virtual std::optional<RowReach> row_reach(const graph::Graph& g, const graph::Node& n, int sc_in, int sc_out) const;
  // The node that makes the cost volume from the two feature maps: where the banded part starts.
  virtual bool makes_cost_volume() const;

  // --- forms ---
  // The op this one is a form of (its own type for an op's first form).
  virtual graph::OpType form_of() const { return type_; }
  virtual FormUse use(const graph::LayerSpec&) const { return FormUse::Never; }
  // Whether this form runs on a device of that class at all (a form that does not is never made there).
  virtual bool runs_on(bool /*cpu_class*/) const { return true; }
  // A per-size form: whether a layer with out_h x out_w output (per slice) runs it, by the built-in rule.
  virtual bool chosen(const graph::LayerSpec&, int /*out_h*/, int /*out_w*/) const { return false; }
  // A per-size form: the boolean field of its class's tile entry that fixes the choice at every size
  // (what `tune` measured); nullptr for none.
  virtual const char* choice_field() const { return nullptr; }

 private:
  graph::OpType type_;
};

// The kind of each op type (graph/op_list.hpp's third column registers it).
const OpKind& op_kind(graph::OpType type);
// The forms other than itself of op `type`, in op_list order.
std::vector<graph::OpType> forms_of(graph::OpType type);

// A conv's reach in rows (kernel, pad, dilation of spec; stride from the scales): CostVolume*, Conv3d*.
RowReach conv_row_reach(const graph::LayerSpec& spec, int sc_in, int sc_out);

}  // namespace psmnet::ops
