#include "ops/layer_specs.hpp"

namespace psmnet::ops {

Conv2dSpec conv2d_spec(const graph::LayerSpec& l) {
  Conv2dSpec s;
  s.cin = l.cin, s.cout = l.cout, s.kernel = l.kernel, s.stride = l.stride;
  s.dilation = l.dilation, s.pad = l.pad, s.relu = l.relu;
  return s;
}
Conv3dSpec conv3d_spec(const graph::LayerSpec& l) { return {l.cin, l.cout, l.stride, l.relu, l.storage, l.out_storage}; }
Deconv3dSpec deconv3d_spec(const graph::LayerSpec& l) { return {l.cin, l.cout, l.relu, l.storage, l.out_storage}; }
std::string io_string(const graph::LayerSpec& l) { return std::to_string(l.cin) + "->" + std::to_string(l.cout); }

}  // namespace psmnet::ops
