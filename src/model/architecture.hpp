// PSMNet's two architectures (stackhourglass, basic) as size-free networks, the graphs made from them for
// one input size, and the checkpoint keys and shapes they expect. Mirrors the upstream PyTorch modules
// layer by layer.
#pragma once
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "graph/graph.hpp"
#include "ops/preprocess.hpp"
#include "psmnet/psmnet.hpp"

namespace psmnet::model {

// Which part of the network a graph holds (model/bands): all of it, the feature net of both images (its
// outputs feat_left and feat_right), or the 3D part of one band of rows (inputs left.features and
// right.features, the band's window of the features' rows).
enum class NetworkPart { Whole, Features, Band };

struct GraphOptions {
  int height = 0, width = 0;  // the user's image size
  int max_disparity = 192;
  bool align_corners = false;
  bool keep_intermediates = false;  // keep features and the final cost alive to be read back (tests)
  bool confidence = false;  // also output the regression's peak softmax probability (Graph::confidence)
  // Run the 3x3 stride-1 convs that ops::Conv2dWinograd::preferred picks as Winograd (with a workspace).
  bool winograd = true;
  // Run the 3x3x3 stride-1 convs that ops::Conv3dWinograd::considered picks as Winograd (with a workspace)
  // where Conv3dWinograd::preferred says so at this size, or where winograd3d_classes says so.
  bool winograd3d = true;
  // Run the cost-volume conv (dres0.0) as ops::CostVolumeSplit (two 2D convs + a combine, with a workspace)
  // instead of the direct conv reading the volume implicitly (OpType::CostVolumeConv3d).
  bool cost_volume_split = true;
  // By tile class (model::layer_tile_key of the layer): Winograd (true) or direct (false) at every size,
  // overriding Conv3dWinograd::preferred. The tile cache's "winograd" field, as `tune` measured it.
  std::map<std::string, bool> winograd3d_classes;
  // fp16 storage (psmnet::Precision::Fp16Storage): the tensors the network marks `half` (the 3D part's, where
  // the memory peak is) are held as half; the feature net, the costs the regression reads and the outputs
  // stay float.
  bool half_storage = false;
  // The device is GPU class (ocl::DeviceInfo::is_cpu false): the 3D Winograd, a CPU form (its GEMM runs one
  // work-item per group holding a 36 KiB private tile), is never chosen; its layers run the direct conv3d.
  bool gpu_class = false;
  NetworkPart part = NetworkPart::Whole;
  // By layer label, whether a layer that may run as 3D Winograd does (above the size rule and the classes):
  // a band's graph takes the whole image's choices, so that its rows are computed as the whole image's.
  std::map<std::string, bool> winograd3d_layers;
  // NetworkPart::Band: the window's rows at 1/4 resolution (a multiple of 4) and the disparity rows it
  // writes at most; height and width stay the whole image's.
  int band_rows4 = 0, band_out_rows = 0;
};

// The architecture as data: a size-free network (its layers, its tensors with channels and extents, its
// nodes in execution order, its named outputs), from which the graph of any input size is made.

// One spatial extent of a tensor: floor(base / div) of a size's base.
struct Extent {
  enum Base { One, MaxDisparity, PaddedHeight, PaddedWidth, Height, Width } base = One;
  int div = 1;
  int of(const GraphOptions& o, const ops::PaddedSize& p) const;
};

struct NetTensor {
  std::string name;
  int c = 1;  // a workspace's floats are set per size from the op table (workspace_floats)
  Extent d, h, w;
  int parent = -1, channel_offset = 0;
  bool half = false;  // held as half with GraphOptions::half_storage (a slice: as its parent)
};

// A node of the size-free network: FLOPs and bytes are filled in per size; a param that depends on the
// size (the regression's max disparity, the cost volume's D/4) is sized_param's value there.
struct NetNode : graph::Node {
  Extent sized_param;  // base One: Node::param as it is
};

struct Network {
  Architecture architecture = Architecture::StackHourglass;
  std::map<std::string, graph::LayerSpec> layers;  // by module path
  std::vector<NetTensor> tensors;
  std::vector<NetNode> nodes;
  int disparity = -1, confidence = -1;     // output tensors (confidence: -1 unless asked for)
  std::map<std::string, int> named_outputs;  // "feat_left", "feat_right", "cost_final"
};

// The network of a concrete architecture for GraphOptions' winograd, winograd3d, confidence, half_storage,
// cost_volume_split and part (half_storage sets the 3D layers' LayerSpec::storage and keeps the
// classifiers' first conv direct); the sizes in o do not matter here.
Network network(Architecture a, const GraphOptions& o);
// The graph of that network for one size (validate_size first). keep_intermediates keeps the named outputs.
// A layer that may run as 3D Winograd (LayerSpec type Conv3dWinograd) gets a Conv3dWinograd node with its
// workspace where runs_winograd3d, else a direct Conv3d node without one (the loaded op runs either).
graph::Graph instantiate(const Network& n, const GraphOptions& o);
// Whether such a layer with h x w output slices runs as Winograd in a graph of options o (never on a GPU class).
bool runs_winograd3d(const graph::LayerSpec& spec, int h, int w, const GraphOptions& o);

// The functions here take a concrete network: Architecture::Auto (known only from a checkpoint) is refused
// by validate_size, which build_graph and so everything else calls first.
// Throws psmnet::Error(InvalidArgument) with a one-line reason for sizes the network cannot run.
void validate_size(Architecture a, const GraphOptions& o);
graph::Graph build_graph(Architecture a, const GraphOptions& o);

// The layers with weights of an architecture, by module path (network(a, ...).layers: no graph is built).
std::map<std::string, graph::LayerSpec> architecture_layers(Architecture a, bool half_storage = false);

// Every tensor the checkpoint must hold for this architecture: (key without 'module.', shape).
std::vector<std::pair<std::string, std::vector<long long>>> expected_tensors(Architecture a);

}  // namespace psmnet::model
