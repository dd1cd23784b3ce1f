// The network as a static list of ops in execution order, for one input size. Tensors are float32 (or half,
// TensorInfo::storage) C x D x H x W; a tensor may be a channel slice of another (concatenation by writing producers into
// slices). The planner gives every root tensor an offset in one device arena.
#pragma once
#include <cstddef>
#include <map>
#include <string>
#include <vector>

#include "graph/op_list.hpp"
#include "ops/storage.hpp"

namespace psmnet::graph {

// The ops are the list's (graph/op_list.hpp: each registers its ops::OpKind); the graph only names them.
enum class OpType {
#define PSMNET_OP_ENUM(name, text, kind) name,
  PSMNET_OPS(PSMNET_OP_ENUM)
#undef PSMNET_OP_ENUM
};
constexpr int kOpTypeCount = 0
#define PSMNET_OP_COUNT(name, text, kind) +1
    PSMNET_OPS(PSMNET_OP_COUNT)
#undef PSMNET_OP_COUNT
    ;
const char* op_name(OpType t);

// A layer with weights, as the checkpoint names it.
struct LayerSpec {
  OpType type{};
  std::string weight_key;  // e.g. "feature_extraction.layer1.0.conv1.0.0.weight"
  std::string bn_prefix;   // e.g. "feature_extraction.layer1.0.conv1.0.1" ("" when the conv has no BatchNorm)
  int cin = 0, cout = 0, kernel = 3, stride = 1, dilation = 1, pad = 1;
  bool relu = false;
  // The forms the layer may run (ops::OpKind::use), the default first: {type} for most. Its nodes name the
  // one they run; type is the op the layer was built as (its weight's shape and BatchNorm fold).
  std::vector<OpType> forms;
  // Of its input, and of its output and residual (Half: the 3D part with fp16 storage); weights are float.
  Storage storage = Storage::Float, out_storage = Storage::Float;
};

struct TensorInfo {
  std::string name;
  int c = 1, d = 1, h = 1, w = 1;
  int parent = -1;         // >= 0: this tensor is channels [channel_offset, channel_offset + c) of parent
  int channel_offset = 0;
  bool is_output = false;  // read back by the host after the last op (lives to the end)
  Storage storage = Storage::Float;  // Half: the 3D part's tensors with fp16 storage (model::NetTensor::half)
  std::size_t elements() const { return std::size_t(c) * d * h * w; }
  std::size_t bytes() const { return elements() * element_bytes(storage); }
};

struct Node {
  OpType type{};
  std::string label;        // unique, human readable: "left.layer2.3.conv1"
  std::string layer;        // key into Graph::layers for ops with weights, else ""
  std::vector<int> inputs;  // tensor ids read (Conv: [in] or [in, residual]; CostVolumeConv3d, CostVolumeSplit: [left, right])
  int output = -1;          // tensor id written
  int workspace = -1;       // >= 0: scratch tensor alive only during this node (Winograd V and M, the split cost volume's maps)
  int param = 0;            // AvgPool: kernel; Preprocess: 0 left / 1 right; Regression: maxdisp
  double flops = 0;         // direct-convolution FLOPs (multiply-add = 2)
  double performed_flops = 0;  // what the node's form multiplies and adds: flops, less for a Winograd form
  std::string performed_kernel;  // the kernel function that performs them ("": all the node's launches)
  std::size_t bytes = 0;    // bytes read + written, weights included, assuming no cache reuse across ops
};

// Where the graph of one band of the 3D part (model/bands) sits in the whole image, for the regression:
// its cost holds 1/4-resolution rows window_row0 .. of global_rows4, and its disparity rows 0 .. out_rows - 1
// are the image's rows out_row0 .. (cropped coordinates). Set per band before its nodes are enqueued.
struct BandPosition {
  int global_rows4 = 0;  // 0: not a band
  int window_row0 = 0;
  int out_row0 = 0, out_rows = 0;
};

struct Graph {
  std::string architecture;  // "stackhourglass" or "basic"
  int height = 0, width = 0;                   // the user's image size
  int padded_height = 0, padded_width = 0, top_pad = 0, right_pad = 0;
  int max_disparity = 0;
  bool align_corners = false;
  std::map<std::string, LayerSpec> layers;
  std::vector<TensorInfo> tensors;
  std::vector<Node> nodes;
  int disparity = -1;  // output tensor id: 1 x 1 x height x width
  // With GraphOptions::confidence: output tensor id of the peak softmax probability, 1 x 1 x height x width.
  // Disparity and confidence are then channels 0 and 1 of one 2 x 1 x height x width root ("head"), so the
  // planner places and keeps them together with no special case; else -1.
  int confidence = -1;
  // Further outputs read back by name (GraphOptions::keep_intermediates: "feat_left", "feat_right",
  // "cost_final"), each also marked TensorInfo::is_output.
  std::map<std::string, int> named_outputs;

  BandPosition band;  // a band's graph only (its height and width are then the band's disparity rows, W)

  double total_flops() const;
};

}  // namespace psmnet::graph
