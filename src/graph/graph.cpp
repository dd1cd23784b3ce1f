#include "graph/graph.hpp"

namespace psmnet::graph {

const char* op_name(OpType t) {
  switch (t) {
    case OpType::Preprocess: return "preprocess";
    case OpType::Conv2d: return "conv2d";
    case OpType::Conv2dWinograd: return "conv2d_winograd";
    case OpType::AvgPool: return "avgpool";
    case OpType::Upsample: return "upsample";
    case OpType::CostVolumeConv3d: return "costvolume_conv3d";
    case OpType::Conv3d: return "conv3d";
    case OpType::Conv3dWinograd: return "conv3d_winograd";
    case OpType::Deconv3d: return "deconv3d";
    case OpType::Regression: return "regression";
  }
  return "?";
}

std::vector<long long> LayerSpec::weight_shape() const {
  switch (type) {
    case OpType::Conv2d:
    case OpType::Conv2dWinograd: return {cout, cin, kernel, kernel};
    case OpType::Deconv3d: return {cin, cout, 3, 3, 3};
    default: return {cout, cin, 3, 3, 3};
  }
}

double Graph::total_flops() const {
  double f = 0;
  for (auto& n : nodes) f += n.flops;
  return f;
}

}  // namespace psmnet::graph
