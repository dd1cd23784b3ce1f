#include "model/tile_candidates.hpp"

#include <algorithm>

namespace psmnet::model {

ops::Conv3dTiles conv3d_default(const ocl::DeviceInfo& d, const ops::Conv3dSpec& s, bool cost_volume) {
  ops::Conv3dTiles t = cost_volume ? ops::Conv3d::channel_vector_tiles(s) : ops::Conv3d::default_tiles(s);
  ops::default_work_group(d, t.wg_x, t.wg_y);
  return t;
}

ops::Deconv3dTiles deconv3d_default(const ocl::DeviceInfo& d, const ops::Deconv3dSpec& s) {
  ops::Deconv3dTiles t = ops::Deconv3d::default_tiles(s);
  ops::default_work_group(d, t.wg_x, t.wg_y);
  return t;
}

std::vector<ops::Conv2dTiles> conv2d_candidates(const ocl::DeviceInfo& d, const ops::Conv2dSpec& s) {
  const ops::Conv2dTiles def = ops::Conv2d::resolve(d, s, {});
  std::vector<ops::Conv2dTiles> c{def};
  const int cmax = std::min(32, ops::pow2_ceil(s.cout));
  for (int co : {8, 16, 32})
    for (int px : d.is_cpu ? std::vector<int>{4, 8, 12, 16} : std::vector<int>{1, 2, 4, 8})
      if (co <= cmax) c.push_back({co, px, def.wg_x, def.wg_y});
  return c;
}

std::vector<ops::Conv3dTiles> conv3d_candidates(const ocl::DeviceInfo& d, const ops::Conv3dSpec& s, bool cost_volume) {
  const ops::Conv3dTiles def = conv3d_default(d, s, cost_volume);
  std::vector<ops::Conv3dTiles> c{def};
  if (s.cout <= 4 && s.stride == 1 && !cost_volume) {
    for (int vectors : {1, 2})
      for (int rows : {2, 4, 8})
        for (int planes : {1, 4, 8, 16}) c.push_back({1, s.cout, vectors, 8, rows, planes, def.wg_x, def.wg_y});
    return c;
  }
  const int co = std::min(16, ops::pow2_ceil(s.cout));
  const int tiles[][2] = {{1, 8}, {1, 16}, {2, 4}, {2, 6}, {2, 8}, {4, 4}};  // {vectors, w}
  for (const auto& t : tiles)
    if (co * t[0] <= std::max(16, 2 * s.cout)) c.push_back({0, co, t[0], t[1], 4, 1, def.wg_x, def.wg_y});
  return c;
}

std::vector<ops::Deconv3dTiles> deconv3d_candidates(const ocl::DeviceInfo& d, const ops::Deconv3dSpec& s) {
  const ops::Deconv3dTiles def = deconv3d_default(d, s);
  std::vector<ops::Deconv3dTiles> c{def};
  const int co = std::min(16, ops::pow2_ceil(s.cout));
  const int tiles[][2] = {{1, 4}, {1, 6}, {1, 8}, {2, 4}, {2, 5}};  // {vectors, x}
  for (const auto& t : tiles) c.push_back({co, t[0], t[1], def.wg_x, def.wg_y});
  return c;
}

std::vector<ops::RegressionTiles> regression_candidates(const ocl::DeviceInfo& d) {
  // Every vector width in the default group, then one-row groups of other widths (each group computes the
  // disparity taps once, so wider groups share them more); tune then tries its 2D shapes on the best.
  const ops::RegressionTiles def = ops::DisparityRegression::resolve(d, {});
  std::vector<ops::RegressionTiles> c{def};
  for (int vec : {1, 4, 8, 16}) c.push_back({vec, def.wg_x, def.wg_y});
  for (int wx : {4, 16, 32, 64}) c.push_back({def.vec, wx, 1});
  c.erase(std::remove_if(c.begin(), c.end(), [&](const ops::RegressionTiles& x) {
            return !ops::DisparityRegression::tile_problem(d, x).empty();  // a GPU's private-memory budget
          }),
          c.end());
  return c;
}

std::vector<ops::WinogradTiles> winograd_gemm_candidates(const graph::LayerSpec& l, const ops::WinogradTiles& def) {
  std::vector<ops::WinogradTiles> c{def};
  for (int co : {4, 8, 16})
    for (int nt : {1, 2, 3, 4})
      if (l.cout % co == 0) c.push_back({co, nt, def.wg_x, def.wg_y});
  return c;
}

}  // namespace psmnet::model
