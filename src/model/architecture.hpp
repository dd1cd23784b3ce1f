// PSMNet's two architectures (stackhourglass, basic) as graphs for one input size, and the checkpoint
// keys and shapes they expect. Mirrors the upstream PyTorch modules layer by layer.
#pragma once
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "graph/graph.hpp"
#include "ops/preprocess.hpp"
#include "psmnet/psmnet.hpp"

namespace psmnet::model {

struct GraphOptions {
  int height = 0, width = 0;  // the user's image size
  int max_disparity = 192;
  bool align_corners = false;
  bool keep_intermediates = false;  // keep features and the final cost alive to be read back (tests)
  bool confidence = false;  // also output the regression's peak softmax probability (Graph::confidence)
  // Run the 3x3 stride-1 convs that ops::Conv2dWinograd::preferred picks as Winograd (with a workspace).
  bool winograd = true;
  // Run the 3x3x3 stride-1 convs that ops::Conv3dWinograd::preferred picks as Winograd (with a workspace).
  bool winograd3d = true;
};

// The functions here take a concrete network: Architecture::Auto (known only from a checkpoint) is refused
// by validate_size, which build_graph and so everything else calls first.
// Throws psmnet::Error(InvalidArgument) with a one-line reason for sizes the network cannot run.
void validate_size(Architecture a, const GraphOptions& o);
graph::Graph build_graph(Architecture a, const GraphOptions& o);

// The layers with weights of an architecture, by module path; they do not depend on the input size.
std::map<std::string, graph::LayerSpec> architecture_layers(Architecture a);

// Every tensor the checkpoint must hold for this architecture: (key without 'module.', shape).
std::vector<std::pair<std::string, std::vector<long long>>> expected_tensors(Architecture a);

}  // namespace psmnet::model
