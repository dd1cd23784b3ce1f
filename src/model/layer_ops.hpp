// The op table: for every graph::OpType, what the engine needs of its op. How to make it (a weighted op
// from its layer spec, the checkpoint's folded tensors and a tile; the others from the node), how to
// enqueue it on a node's bound views, its weight bytes, its tile class and the tiles `tune` tries, its
// workspace. A new op is its kernel, its ops/ files, one entry here and one builder call.
#pragma once
#include <cstddef>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "cl/runtime.hpp"
#include "graph/graph.hpp"
#include "model/weights.hpp"
#include "ops/conv2d.hpp"
#include "ops/tensor.hpp"

namespace psmnet::model {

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
};

class LayerOp {
 public:
  virtual ~LayerOp() = default;
  // The op's shape and view checks on the node's bound views (InvalidArgument naming the node's label);
  // the plan cache calls it once per node when it makes a plan, so enqueue only sets arguments and enqueues.
  virtual void validate(const NodeIo& io) const = 0;
  virtual void enqueue(ocl::Runtime& rt, const NodeIo& io) = 0;
  virtual std::size_t weight_bytes() const { return 0; }
};

// Where a tile comes from, so that a tile the op refuses is blamed on the right thing.
struct TileSource {
  const nlohmann::json* tiles = nullptr;  // nullptr: the op's defaults
  std::string cache_path;                 // "" when the tiles are not from a cache file (tune's candidates)
  std::string key;                        // the layer class
  // A layer of both forms (a 3D Winograd class): its direct form's source (nullptr: that form's defaults).
  const TileSource* direct = nullptr;
};

struct OpEntry {
  graph::OpType type;
  // Ops with weights (LayerSpec of this type): made once per layer at load. Throws InvalidArgument naming
  // the cache and the layer for a tile the op refuses; a kernel that fails to build stays Error(OpenCL).
  std::unique_ptr<LayerOp> (*make_layer)(ocl::Runtime& rt, const graph::LayerSpec& spec, const FoldedLayer& weights,
                                         const TileSource& tiles);
  // Ops without weights: made per distinct instance_key (one kernel build per variant), with the tile
  // resolve_node_tiles gave (an empty object for the ops that are not tunable).
  std::unique_ptr<LayerOp> (*make_node)(ocl::Runtime& rt, const graph::Graph& g, const graph::Node& n,
                                        const nlohmann::json& tiles);
  std::string (*instance_key)(const graph::Graph& g, const graph::Node& n);
  // Device bytes of the layer's weights with this device's default tiles (plan_memory without a model).
  std::size_t (*weight_bytes)(const ocl::DeviceInfo& device, const graph::LayerSpec& spec);
  // Tunable ops: the tile class ("" if not tunable), the JSON of the default tile and of the tiles to try.
  // An op without weights is one tile class whatever its node: both get its weightless_spec.
  std::string (*tile_key)(const graph::LayerSpec& spec);
  std::vector<nlohmann::json> (*tile_candidates)(const ocl::DeviceInfo& device, const graph::LayerSpec& spec);
  // Floats of scratch a node needs for an out_h x out_w output (0: none).
  std::size_t (*workspace_floats)(const graph::LayerSpec& spec, int out_h, int out_w);
  // Axis of the output channel in the PyTorch weight (1 for transposed convs): where BatchNorm folds in.
  int out_channel_axis;
  // The node's FLOPs in a graph of one size (multiply-add = 2; nullptr: none counted).
  double (*flops)(const graph::Graph& g, const graph::Node& n);
  // Ops with weights: the PyTorch shape of the layer's weight_key.
  std::vector<long long> (*weight_shape)(const graph::LayerSpec& spec);
  // Tunable ops without weights: the source's tile read over the device default and checked (refused as
  // make_layer refuses), as JSON for make_node. The loader resolves it once per model, tune per candidate.
  nlohmann::json (*resolve_node_tiles)(const ocl::DeviceInfo& device, const TileSource& tiles);
};

const OpEntry& op_entry(graph::OpType type);

// The layer's op spec (one conversion from a LayerSpec, used by the table and the builder).
ops::Conv2dSpec conv2d_spec(const graph::LayerSpec& spec);

// The PyTorch shape of a layer's weight tensor (its entry's weight_shape).
std::vector<long long> weight_shape(const graph::LayerSpec& spec);

// The tile class of a layer ("" when its op is not tunable): layers with the same key share tuned tiles.
std::string layer_tile_key(const graph::LayerSpec& spec);

// A layer that may run as 3D Winograd (type Conv3dWinograd) as a direct Conv3d: its other form.
graph::LayerSpec direct_form(const graph::LayerSpec& spec);
// The algorithm field of a 3D Winograd class's tile entry ("winograd": true/false, what `tune` chose for
// every size); nullopt when absent (Conv3dWinograd::preferred by size). Refuses another value as make_layer does.
constexpr const char* kAlgorithmField = "winograd";
std::optional<bool> winograd_choice(const TileSource& src);

// What an op without weights gives its entry's tile_key and tile_candidates: a spec holding only its type.
graph::LayerSpec weightless_spec(graph::OpType type);
// A node's spec for those: its layer's, else its op's weightless_spec.
graph::LayerSpec node_spec(const graph::Graph& g, const graph::Node& n);

// Work-group shapes `tune` tries on the best register tile of a class.
std::vector<std::pair<int, int>> work_group_candidates(const ocl::DeviceInfo& device);

}  // namespace psmnet::model
