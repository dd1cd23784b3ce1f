// The naive 2D convolution both conv2d kernels (direct and Winograd) are tested against: the host
// reference selftest uses (src/selftest/references), with the tests' argument order.
#pragma once
#include <vector>

#include "ops/conv2d.hpp"
#include "selftest/references.hpp"

namespace psmnet::test {

// out = act(conv(in) + bias [+ res]), PyTorch semantics, accumulated in double; Ho x Wo is the output's size.
inline std::vector<float> naive_conv2d(const ops::Conv2dSpec& s, const std::vector<float>& in, int H, int W,
                                       const std::vector<float>& w, const std::vector<float>& b,
                                       const std::vector<float>* res, int Ho, int Wo) {
  int oh = 0, ow = 0;
  std::vector<float> out =
      selftest::conv2d(in, s.cin, H, W, w, b, s.cout, s.kernel, s.stride, s.pad, s.dilation, res, s.relu, oh, ow);
  if (oh != Ho || ow != Wo) out.clear();  // a caller's wrong size: compare() then fails
  return out;
}

}  // namespace psmnet::test
