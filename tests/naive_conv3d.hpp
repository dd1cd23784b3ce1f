// The naive cost volume and 3D convolution the conv3d kernels (direct, implicit cost volume, split cost
// volume) are tested against: selftest's host references, with the tests' volume shapes.
#pragma once
#include <algorithm>
#include <cstddef>
#include <vector>

#include "selftest/references.hpp"

namespace psmnet::test {

struct Vol {
  int c, d, h, w;
  std::size_t size() const { return std::size_t(c) * d * h * w; }
};

// out = act(conv3x3x3(in, pad 1, stride) + bias [+ res]); weights [cout][cin][3][3][3]: the host reference
// selftest uses (src/selftest/references).
inline std::vector<float> naive_conv3d(const std::vector<float>& in, const Vol& iv, const std::vector<float>& w,
                                       const std::vector<float>& b, int cout, int stride,
                                       const std::vector<float>* res, bool relu, Vol* out_vol = nullptr) {
  if (out_vol) *out_vol = {cout, (iv.d - 1) / stride + 1, (iv.h - 1) / stride + 1, (iv.w - 1) / stride + 1};
  return selftest::conv3d(in, iv.c, iv.d, iv.h, iv.w, w, b, cout, stride, res, relu);
}

// PSMNet's cost volume: 2C x disparities x H x W from C x H x W features (selftest's reference).
inline std::vector<float> naive_cost_volume(const std::vector<float>& left, const std::vector<float>& right,
                                            int c, int disp, int h, int w) {
  return selftest::cost_volume(left, right, c, disp, h, w);
}

}  // namespace psmnet::test
