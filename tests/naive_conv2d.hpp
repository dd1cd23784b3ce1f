// The naive 2D convolution both conv2d kernels (direct and Winograd) are tested against.
#pragma once
#include <cstddef>
#include <vector>

#include "ops/conv2d.hpp"

namespace psmnet::test {

// out = act(conv(in) + bias [+ res]), PyTorch semantics, accumulated in double.
inline std::vector<float> naive_conv2d(const ops::Conv2dSpec& s, const std::vector<float>& in, int H, int W,
                             const std::vector<float>& w, const std::vector<float>& b, const std::vector<float>* res,
                             int Ho, int Wo) {
  const int k = s.kernel;
  std::vector<float> out(std::size_t(s.cout) * Ho * Wo);
  for (int co = 0; co < s.cout; ++co)
    for (int oy = 0; oy < Ho; ++oy)
      for (int ox = 0; ox < Wo; ++ox) {
        double acc = b[co];
        for (int ci = 0; ci < s.cin; ++ci)
          for (int ky = 0; ky < k; ++ky) {
            const int iy = oy * s.stride - s.pad + ky * s.dilation;
            if (iy < 0 || iy >= H) continue;
            for (int kx = 0; kx < k; ++kx) {
              const int ix = ox * s.stride - s.pad + kx * s.dilation;
              if (ix < 0 || ix >= W) continue;
              acc += double(in[(std::size_t(ci) * H + iy) * W + ix]) * w[((std::size_t(co) * s.cin + ci) * k + ky) * k + kx];
            }
          }
        const std::size_t idx = (std::size_t(co) * Ho + oy) * Wo + ox;
        if (res) acc += (*res)[idx];
        if (s.relu && acc < 0) acc = 0;
        out[idx] = float(acc);
      }
  return out;
}

}  // namespace psmnet::test
