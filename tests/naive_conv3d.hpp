// The naive cost volume and 3D convolution the conv3d kernels (direct, implicit cost volume, split cost
// volume) are tested against.
#pragma once
#include <algorithm>
#include <cstddef>
#include <vector>

namespace psmnet::test {

struct Vol {
  int c, d, h, w;
  std::size_t size() const { return std::size_t(c) * d * h * w; }
};

// out = act(conv3x3x3(in, pad 1, stride) + bias [+ res]); weights [cout][cin][3][3][3].
inline std::vector<float> naive_conv3d(const std::vector<float>& in, const Vol& iv, const std::vector<float>& w,
                                       const std::vector<float>& b, int cout, int stride,
                                       const std::vector<float>* res, bool relu, Vol* out_vol = nullptr) {
  const int od = (iv.d - 1) / stride + 1, oh = (iv.h - 1) / stride + 1, ow = (iv.w - 1) / stride + 1;
  std::vector<float> out(std::size_t(cout) * od * oh * ow);
  for (int co = 0; co < cout; ++co)
    for (int z = 0; z < od; ++z)
      for (int y = 0; y < oh; ++y)
        for (int x = 0; x < ow; ++x) {
          double s = b[co];
          for (int ci = 0; ci < iv.c; ++ci)
            for (int kz = 0; kz < 3; ++kz)
              for (int ky = 0; ky < 3; ++ky)
                for (int kx = 0; kx < 3; ++kx) {
                  const int iz = z * stride - 1 + kz, iy = y * stride - 1 + ky, ix = x * stride - 1 + kx;
                  if (iz < 0 || iz >= iv.d || iy < 0 || iy >= iv.h || ix < 0 || ix >= iv.w) continue;
                  s += double(in[((std::size_t(ci) * iv.d + iz) * iv.h + iy) * iv.w + ix]) *
                       w[((std::size_t(co) * iv.c + ci) * 27) + kz * 9 + ky * 3 + kx];
                }
          const std::size_t o = ((std::size_t(co) * od + z) * oh + y) * ow + x;
          if (res) s += (*res)[o];
          if (relu) s = std::max(s, 0.0);
          out[o] = float(s);
        }
  if (out_vol) *out_vol = {cout, od, oh, ow};
  return out;
}

// PSMNet's cost volume: 2C x disparities x H x W from C x H x W features.
inline std::vector<float> naive_cost_volume(const std::vector<float>& left, const std::vector<float>& right,
                                            int c, int disp, int h, int w) {
  std::vector<float> cost(std::size_t(2 * c) * disp * h * w, 0.f);
  for (int ci = 0; ci < c; ++ci)
    for (int d = 0; d < disp; ++d)
      for (int y = 0; y < h; ++y)
        for (int x = d; x < w; ++x) {
          const std::size_t f = (std::size_t(ci) * h + y) * w;
          cost[((std::size_t(ci) * disp + d) * h + y) * w + x] = left[f + x];
          cost[((std::size_t(ci + c) * disp + d) * h + y) * w + x] = right[f + x - d];
        }
  return cost;
}

}  // namespace psmnet::test
