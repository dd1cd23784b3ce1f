#include "ops/tile_candidates.hpp"

#include <algorithm>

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

Conv3dTiles conv3d_default(const ocl::DeviceInfo& d, const Conv3dSpec& s, bool cost_volume) {
  Conv3dTiles t = cost_volume ? Conv3d::channel_vector_tiles(s) : Conv3d::default_tiles(s);
  default_work_group(d, t.wg_x, t.wg_y);
  return t;
}

Deconv3dTiles deconv3d_default(const ocl::DeviceInfo& d, const Deconv3dSpec& s) {
  Deconv3dTiles t = Deconv3d::default_tiles(s);
  default_work_group(d, t.wg_x, t.wg_y);
  return t;
}

std::vector<Conv2dTiles> conv2d_candidates(const ocl::DeviceInfo& d, const Conv2dSpec& s) {
  const Conv2dTiles def = Conv2d::resolve(d, s, {});
  std::vector<Conv2dTiles> c{def};
  const int cmax = std::min(32, pow2_ceil(s.cout));
  for (int co : {8, 16, 32})
    for (int px : d.is_cpu ? std::vector<int>{4, 8, 12, 16} : std::vector<int>{1, 2, 4, 8})
      if (co <= cmax) c.push_back({co, px, def.wg_x, def.wg_y});
  return c;
}

std::vector<Conv3dTiles> conv3d_candidates(const ocl::DeviceInfo& d, const Conv3dSpec& s, bool cost_volume) {
  const Conv3dTiles def = conv3d_default(d, s, cost_volume);
  std::vector<Conv3dTiles> c{def};
  if (s.cout <= 4 && s.stride == 1 && !cost_volume) {
    for (int vectors : {1, 2})
      for (int rows : {2, 4, 8})
        for (int planes : {1, 4, 8, 16}) c.push_back({1, s.cout, vectors, 8, rows, planes, def.wg_x, def.wg_y});
    return c;
  }
  const int co = std::min(16, pow2_ceil(s.cout));
  const int tiles[][2] = {{1, 8}, {1, 16}, {2, 4}, {2, 6}, {2, 8}, {4, 4}};  // {vectors, w}
  for (const auto& t : tiles)
    if (co * t[0] <= std::max(16, 2 * s.cout)) c.push_back({0, co, t[0], t[1], 4, 1, def.wg_x, def.wg_y});
  return c;
}

std::vector<Deconv3dTiles> deconv3d_candidates(const ocl::DeviceInfo& d, const Deconv3dSpec& s) {
  const Deconv3dTiles def = deconv3d_default(d, s);
  std::vector<Deconv3dTiles> c{def};
  const int co = std::min(16, pow2_ceil(s.cout));
  const int tiles[][2] = {{1, 4}, {1, 6}, {1, 8}, {2, 4}, {2, 5}};  // {vectors, x}
  for (const auto& t : tiles) c.push_back({co, t[0], t[1], def.wg_x, def.wg_y});
  return c;
}

std::vector<RegressionTiles> regression_candidates(const ocl::DeviceInfo& d) {
  // Every vector width in the default group, then one-row groups of other widths (each group computes the
  // disparity taps once, so wider groups share them more); tune then tries its 2D shapes on the best.
  const RegressionTiles def = DisparityRegression::resolve(d, {});
  std::vector<RegressionTiles> c{def};
  for (int vec : {1, 4, 8, 16}) c.push_back({vec, def.wg_x, def.wg_y});
  for (int wx : {4, 16, 32, 64}) c.push_back({def.vec, wx, 1});
  c.erase(std::remove_if(c.begin(), c.end(), [&](const RegressionTiles& x) {
            return !DisparityRegression::tile_problem(d, x).empty();  // a GPU's private-memory budget
          }),
          c.end());
  return c;
}

std::vector<WinogradTiles> winograd_gemm_candidates(const graph::LayerSpec& l, const WinogradTiles& def) {
  std::vector<WinogradTiles> c{def};
  for (int co : {4, 8, 16})
    for (int nt : {1, 2, 3, 4})
      if (l.cout % co == 0) c.push_back({co, nt, def.wg_x, def.wg_y});
  return c;
}

std::vector<std::pair<int, int>> work_group_candidates(const ocl::DeviceInfo& device) {
  if (device.is_cpu) return {{4, 4}, {8, 1}, {8, 2}, {16, 1}, {2, 8}};
  return {{8, 8}, {16, 4}, {16, 8}, {32, 2}, {32, 4}};
}

}  // namespace psmnet::ops
