// The register tiles of the ops with weights that the op table starts from on a device (the op's default
// with the device class's work-group) and the candidates `psmnet-cl tune` times (that default first).
#pragma once
#include <vector>

#include "cl/runtime.hpp"
#include "graph/graph.hpp"
#include "ops/conv2d.hpp"
#include "ops/conv2d_winograd.hpp"
#include "ops/conv3d.hpp"
#include "ops/deconv3d.hpp"
#include "ops/disparity_regression.hpp"

namespace psmnet::model {

// cost_volume: the cost-volume entry point of Conv3d (no W-vector kernel there).
ops::Conv3dTiles conv3d_default(const ocl::DeviceInfo& d, const ops::Conv3dSpec& s, bool cost_volume);
ops::Deconv3dTiles deconv3d_default(const ocl::DeviceInfo& d, const ops::Deconv3dSpec& s);

std::vector<ops::Conv2dTiles> conv2d_candidates(const ocl::DeviceInfo& d, const ops::Conv2dSpec& s);
std::vector<ops::Conv3dTiles> conv3d_candidates(const ocl::DeviceInfo& d, const ops::Conv3dSpec& s, bool cost_volume);
std::vector<ops::Deconv3dTiles> deconv3d_candidates(const ocl::DeviceInfo& d, const ops::Deconv3dSpec& s);
std::vector<ops::RegressionTiles> regression_candidates(const ocl::DeviceInfo& d);
// The Winograd GEMM register tiles (2D and 3D): the default first, then those whose co divides cout (the
// graph plans the workspace for the default's).
std::vector<ops::WinogradTiles> winograd_gemm_candidates(const graph::LayerSpec& l, const ops::WinogradTiles& def);

}  // namespace psmnet::model
