// PSMNet's two architectures (stackhourglass, basic) as size-free networks, the graphs made from them for
// one input size, and the checkpoint keys and shapes they expect. Mirrors the upstream PyTorch modules
// layer by layer.
#pragma once
#include <map>
#include <set>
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
  // Forms (ops::OpKind::use) the network never gives a layer: e.g. {Conv2dWinograd, Conv3dWinograd,
  // CostVolumeSplit} builds the all-direct graph (tests).
  std::set<graph::OpType> forms_off;
  // By a per-size form's tile class (its OpKind::tile_key): whether it runs at every size, overriding its
  // built-in size rule (OpKind::chosen). The tile cache's choice field (e.g. "winograd"), as `tune` measured it.
  std::map<std::string, bool> tuned_forms;
  // fp16 storage (psmnet::Precision::Fp16Storage): the tensors the network marks `half` (the 3D part's, where
  // the memory peak is) are held as half; the feature net, the costs the regression reads and the outputs
  // stay float.
  bool half_storage = false;
  // The device is GPU class (ocl::DeviceInfo::is_cpu false): forms that do not run there (OpKind::runs_on)
  // are never chosen.
  bool gpu_class = false;
  // The device's compute units (ocl::DeviceInfo::compute_units; 0: unknown, taken as 1): ops that split
  // their work by them plan their workspaces by them (OpKind::workspace_floats).
  unsigned compute_units = 0;
  NetworkPart part = NetworkPart::Whole;
  // By layer label, the form a layer of several forms runs (above the size rules and tuned_forms): a band's
  // graph takes the whole image's choices, so that its rows are computed as the whole image's.
  std::map<std::string, graph::OpType> layer_forms;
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
  int c = 1;  // a workspace's floats are set per size by its node's form (OpKind::workspace_floats)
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

// The network of a concrete architecture for GraphOptions' forms_off, confidence, half_storage and part
// (half_storage sets the 3D layers' LayerSpec::storage and keeps the classifiers' first conv direct); the
// sizes in o do not matter here. Each layer lists its forms (LayerSpec::forms) and gets a workspace tensor
// where one of them needs it.
Network network(Architecture a, const GraphOptions& o);
// The graph of that network for one size (validate_size first). keep_intermediates keeps the named outputs.
// Each node of a layer of several forms runs chosen_form's (a workspace only where that form needs one).
graph::Graph instantiate(const Network& n, const GraphOptions& o);
// The form a layer (of node `label`) with h x w output slices runs in a graph of options o: o.layer_forms'
// if it names the label, else the first per-size form that runs on the device class and is chosen (by
// o.tuned_forms, else its size rule), else the layer's first form.
graph::OpType chosen_form(const graph::LayerSpec& spec, const std::string& label, int h, int w, const GraphOptions& o);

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
