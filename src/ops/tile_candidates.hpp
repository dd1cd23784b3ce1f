// The register tiles the op kinds start from on a device (the op's default with the device class's
// work-group) and the candidates `psmnet-cl tune` times (that default first).
#pragma once
#include <string>
#include <utility>
#include <vector>

#include "cl/runtime.hpp"
#include "graph/graph.hpp"
#include "ops/conv2d.hpp"
#include "ops/conv2d_winograd.hpp"
#include "ops/conv3d.hpp"
#include "ops/deconv3d.hpp"
#include "ops/disparity_regression.hpp"

namespace psmnet::ops {

// A layer's spec as each conv's host class takes it.
Conv2dSpec conv2d_spec(const graph::LayerSpec& l);
Conv3dSpec conv3d_spec(const graph::LayerSpec& l);
Deconv3dSpec deconv3d_spec(const graph::LayerSpec& l);
// "cin->cout", the start of the conv classes' tile keys.
std::string io_string(const graph::LayerSpec& l);

// cost_volume: the cost-volume entry point of Conv3d (no W-vector kernel there).
Conv3dTiles conv3d_default(const ocl::DeviceInfo& d, const Conv3dSpec& s, bool cost_volume);
Deconv3dTiles deconv3d_default(const ocl::DeviceInfo& d, const Deconv3dSpec& s);

std::vector<Conv2dTiles> conv2d_candidates(const ocl::DeviceInfo& d, const Conv2dSpec& s);
std::vector<Conv3dTiles> conv3d_candidates(const ocl::DeviceInfo& d, const Conv3dSpec& s, bool cost_volume);
std::vector<Deconv3dTiles> deconv3d_candidates(const ocl::DeviceInfo& d, const Deconv3dSpec& s);
std::vector<RegressionTiles> regression_candidates(const ocl::DeviceInfo& d);
// The Winograd GEMM register tiles (2D and 3D): the default first, then those whose co divides cout (the
// graph plans the workspace for the default's).
std::vector<WinogradTiles> winograd_gemm_candidates(const graph::LayerSpec& l, const WinogradTiles& def);

// Work-group shapes `tune` tries on the best register tile of a class.
std::vector<std::pair<int, int>> work_group_candidates(const ocl::DeviceInfo& device);

}  // namespace psmnet::ops
