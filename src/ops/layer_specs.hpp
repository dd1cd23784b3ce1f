// A graph layer's spec as each conv's host class takes it (the op kinds' and the tests' one conversion).
#pragma once
#include <string>

#include "graph/graph.hpp"
#include "ops/conv2d.hpp"
#include "ops/conv3d.hpp"
#include "ops/deconv3d.hpp"

namespace psmnet::ops {

Conv2dSpec conv2d_spec(const graph::LayerSpec& l);
Conv3dSpec conv3d_spec(const graph::LayerSpec& l);
Deconv3dSpec deconv3d_spec(const graph::LayerSpec& l);
// "cin->cout", the start of the conv classes' tile keys.
std::string io_string(const graph::LayerSpec& l);

}  // namespace psmnet::ops
