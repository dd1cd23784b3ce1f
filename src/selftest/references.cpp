#include "selftest/references.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>

namespace psmnet::selftest {
namespace {

std::size_t at3(int c, int y, int x, int h, int w) { return (std::size_t(c) * h + y) * w + x; }
std::size_t at4(int c, int z, int y, int x, int d, int h, int w) { return ((std::size_t(c) * d + z) * h + y) * w + x; }

double act(double v, const std::vector<float>* residual, std::size_t i, bool relu) {
  if (residual) v += (*residual)[i];
  return relu && v < 0 ? 0.0 : v;
}

}  // namespace

LinearTap linear_tap(int dst, int in, int out, bool align) {
  if (in == out) return {dst, dst, 1.f, 0.f};
  const float scale = align ? (out > 1 ? float(in - 1) / float(out - 1) : 0.f) : float(in) / float(out);
  float src = align ? scale * float(dst) : scale * (float(dst) + 0.5f) - 0.5f;
  if (!align && src < 0.f) src = 0.f;
  const int i0 = std::min(int(std::floor(src)), in - 1);
  const float l1 = std::min(std::max(src - float(i0), 0.f), 1.f);
  return {i0, i0 < in - 1 ? i0 + 1 : i0, 1.f - l1, l1};
}

std::vector<float> conv2d(const std::vector<float>& in, int cin, int h, int w, const std::vector<float>& wt,
                          const std::vector<float>& bias, int cout, int k, int stride, int pad, int dil,
                          const std::vector<float>* residual, bool relu, int& oh, int& ow) {
  oh = (h + 2 * pad - dil * (k - 1) - 1) / stride + 1;
  ow = (w + 2 * pad - dil * (k - 1) - 1) / stride + 1;
  std::vector<float> out(std::size_t(cout) * oh * ow);
  for (int co = 0; co < cout; ++co)
    for (int y = 0; y < oh; ++y)
      for (int x = 0; x < ow; ++x) {
        double s = bias[co];
        for (int ci = 0; ci < cin; ++ci)
          for (int ky = 0; ky < k; ++ky)
            for (int kx = 0; kx < k; ++kx) {
              const int iy = y * stride - pad + ky * dil, ix = x * stride - pad + kx * dil;
              if (iy >= 0 && iy < h && ix >= 0 && ix < w)
                s += double(in[at3(ci, iy, ix, h, w)]) * wt[((std::size_t(co) * cin + ci) * k + ky) * k + kx];
            }
        const std::size_t o = at3(co, y, x, oh, ow);
        out[o] = float(act(s, residual, o, relu));
      }
  return out;
}

std::vector<float> conv3d(const std::vector<float>& in, int cin, int d, int h, int w, const std::vector<float>& wt,
                          const std::vector<float>& bias, int cout, int stride, const std::vector<float>* residual,
                          bool relu) {
  const int od = (d - 1) / stride + 1, oh = (h - 1) / stride + 1, ow = (w - 1) / stride + 1;
  std::vector<float> out(std::size_t(cout) * od * oh * ow);
  for (int co = 0; co < cout; ++co)
    for (int z = 0; z < od; ++z)
      for (int y = 0; y < oh; ++y)
        for (int x = 0; x < ow; ++x) {
          double s = bias[co];
          for (int ci = 0; ci < cin; ++ci)
            for (int kz = 0; kz < 3; ++kz)
              for (int ky = 0; ky < 3; ++ky)
                for (int kx = 0; kx < 3; ++kx) {
                  const int iz = z * stride + kz - 1, iy = y * stride + ky - 1, ix = x * stride + kx - 1;
                  if (iz < 0 || iz >= d || iy < 0 || iy >= h || ix < 0 || ix >= w) continue;
                  s += double(in[at4(ci, iz, iy, ix, d, h, w)]) *
                       wt[(std::size_t(co) * cin + ci) * 27 + std::size_t(kz * 9 + ky * 3 + kx)];
                }
          const std::size_t o = at4(co, z, y, x, od, oh, ow);
          out[o] = float(act(s, residual, o, relu));
        }
  return out;
}

std::vector<float> deconv3d(const std::vector<float>& in, int cin, int d, int h, int w, const std::vector<float>& wt,
                            const std::vector<float>& bias, int cout, const std::vector<float>* residual, bool relu) {
  // As PyTorch defines it, a scatter (the kernel gathers): every input voxel adds in * W[ci][co][k] to
  // out[o = 2 * i - 1 + k] per axis, the output being 2x the input (output_padding 1 gives the last row).
  const int od = 2 * d, oh = 2 * h, ow = 2 * w;
  std::vector<double> acc(std::size_t(cout) * od * oh * ow, 0.0);
  for (int ci = 0; ci < cin; ++ci)
    for (int iz = 0; iz < d; ++iz)
      for (int iy = 0; iy < h; ++iy)
        for (int ix = 0; ix < w; ++ix) {
          const double v = in[at4(ci, iz, iy, ix, d, h, w)];
          for (int co = 0; co < cout; ++co)
            for (int kz = 0; kz < 3; ++kz)
              for (int ky = 0; ky < 3; ++ky)
                for (int kx = 0; kx < 3; ++kx) {
                  const int z = 2 * iz - 1 + kz, y = 2 * iy - 1 + ky, x = 2 * ix - 1 + kx;
                  if (z < 0 || z >= od || y < 0 || y >= oh || x < 0 || x >= ow) continue;
                  acc[at4(co, z, y, x, od, oh, ow)] += v * wt[(std::size_t(ci) * cout + co) * 27 + std::size_t(kz * 9 + ky * 3 + kx)];
                }
        }
  std::vector<float> out(acc.size());
  const std::size_t per_c = std::size_t(od) * oh * ow;
  for (std::size_t o = 0; o < acc.size(); ++o) out[o] = float(act(acc[o] + bias[o / per_c], residual, o, relu));
  return out;
}

std::vector<float> cost_volume(const std::vector<float>& left, const std::vector<float>& right, int c, int disp, int h,
                               int w) {
  std::vector<float> out(std::size_t(2 * c) * disp * h * w, 0.f);
  for (int ch = 0; ch < c; ++ch)
    for (int i = 0; i < disp; ++i)
      for (int y = 0; y < h; ++y)
        for (int x = i; x < w; ++x) {
          out[at4(ch, i, y, x, disp, h, w)] = left[at3(ch, y, x, h, w)];
          out[at4(c + ch, i, y, x, disp, h, w)] = right[at3(ch, y, x - i, h, w)];
        }
  return out;
}

std::vector<float> avg_pool(const std::vector<float>& in, int c, int h, int w, int k) {
  const int oh = h / k, ow = w / k;
  std::vector<float> out(std::size_t(c) * oh * ow);
  for (int ch = 0; ch < c; ++ch)
    for (int y = 0; y < oh; ++y)
      for (int x = 0; x < ow; ++x) {
        double s = 0;
        for (int dy = 0; dy < k; ++dy)
          for (int dx = 0; dx < k; ++dx) s += in[at3(ch, y * k + dy, x * k + dx, h, w)];
        out[at3(ch, y, x, oh, ow)] = float(s / (k * k));
      }
  return out;
}

std::vector<float> upsample_bilinear(const std::vector<float>& in, int c, int h, int w, int oh, int ow, bool align) {
  std::vector<float> out(std::size_t(c) * oh * ow);
  for (int ch = 0; ch < c; ++ch)
    for (int y = 0; y < oh; ++y) {
      const LinearTap ty = linear_tap(y, h, oh, align);
      const int y0 = ty.i0, y1 = ty.i1;
      const double ly = ty.l1;
      for (int x = 0; x < ow; ++x) {
        const LinearTap tx = linear_tap(x, w, ow, align);
        const int x0 = tx.i0, x1 = tx.i1;
        const double lx = tx.l1;
        auto v = [&](int yy, int xx) { return double(in[at3(ch, yy, xx, h, w)]); };
        out[at3(ch, y, x, oh, ow)] = float((1 - ly) * ((1 - lx) * v(y0, x0) + lx * v(y0, x1)) +
                                           ly * ((1 - lx) * v(y1, x0) + lx * v(y1, x1)));
      }
    }
  return out;
}

std::vector<float> preprocess(const std::vector<std::uint8_t>& bgr, int h, int w, int hp, int wp) {
  const double mean[3] = {0.485, 0.456, 0.406}, stdev[3] = {0.229, 0.224, 0.225};  // R, G, B
  std::vector<float> out(std::size_t(3) * hp * wp, 0.f);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c)
        out[at3(c, y + hp - h, x, hp, wp)] =
            float((bgr[(std::size_t(y) * w + x) * 3 + std::size_t(2 - c)] / 255.0 - mean[c]) / stdev[c]);
  return out;
}

void disparity_regression(const std::vector<float>& cost, int d4, int h4, int w4, bool align, int top_pad, int out_h,
                          int out_w, std::vector<float>& disparity, std::vector<float>& confidence) {
  const int D = 4 * d4, H = 4 * h4, W = 4 * w4;
  disparity.assign(std::size_t(out_h) * out_w, 0.f);
  confidence.assign(disparity.size(), 0.f);
  std::vector<double> v(static_cast<std::size_t>(D));
  for (int oy = 0; oy < out_h; ++oy)
    for (int ox = 0; ox < out_w; ++ox) {
      const LinearTap ty = linear_tap(oy + top_pad, h4, H, align), tx = linear_tap(ox, w4, W, align);
      const int y0 = ty.i0, y1 = ty.i1, x0 = tx.i0, x1 = tx.i1;
      const double ly = ty.l1, lx = tx.l1;
      double peak = -INFINITY;
      for (int d = 0; d < D; ++d) {
        const LinearTap tz = linear_tap(d, d4, D, align);
        const int z0 = tz.i0, z1 = tz.i1;
        const double lz = tz.l1;
        auto c = [&](int z, int y, int x) { return double(cost[at3(z, y, x, h4, w4)]); };
        auto plane = [&](int z) {
          return (1 - ly) * ((1 - lx) * c(z, y0, x0) + lx * c(z, y0, x1)) + ly * ((1 - lx) * c(z, y1, x0) + lx * c(z, y1, x1));
        };
        v[std::size_t(d)] = (1 - lz) * plane(z0) + lz * plane(z1);
        peak = std::max(peak, v[std::size_t(d)]);
      }
      double sum = 0, weighted = 0, top = 0;
      for (int d = 0; d < D; ++d) {
        const double e = std::exp(v[std::size_t(d)] - peak);
        sum += e;
        weighted += d * e;
        top = std::max(top, e);
      }
      disparity[std::size_t(oy) * out_w + ox] = float(weighted / sum);
      confidence[std::size_t(oy) * out_w + ox] = float(top / sum);
    }
}

float fma_peak(int id, int iters, float a, float b, int nacc) {
  const float base = float(id) * 1e-3f;
  float s = 0.f;
  // Every lane of a float16 chain holds the same value, so one scalar chain stands for 16 lanes.
  for (int k = 0; k < nacc; ++k) {
    float acc = base + float(k);
    for (int i = 0; i < iters; ++i) acc = std::fma(acc, a, b);
    s += 16.f * acc;
  }
  return s;
}

}  // namespace psmnet::selftest
