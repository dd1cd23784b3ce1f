// Host references of every kernel, written the plain way (loops in double where they sum) from PyTorch's
// definitions, never from the kernels: psmnet-cl selftest compares the device against these, and the
// tests use the same ones (one set of references; tests/naive_conv3d.hpp and test_util.hpp wrap them).
#pragma once
#include <cstdint>
#include <vector>

namespace psmnet::selftest {

// All tensors are dense C x D x H x W float32 (2D: D = 1), PyTorch weight orders.

// conv2d: weights [cout][cin][k][k]; out = act(conv + bias [+ residual]), ReLU after the residual add.
std::vector<float> conv2d(const std::vector<float>& in, int cin, int h, int w, const std::vector<float>& weights,
                          const std::vector<float>& bias, int cout, int k, int stride, int pad, int dilation,
                          const std::vector<float>* residual, bool relu, int& out_h, int& out_w);

// conv3d 3x3x3, pad 1: weights [cout][cin][3][3][3].
std::vector<float> conv3d(const std::vector<float>& in, int cin, int d, int h, int w, const std::vector<float>& weights,
                          const std::vector<float>& bias, int cout, int stride, const std::vector<float>* residual,
                          bool relu);

// ConvTranspose3d(k 3, stride 2, pad 1, output_padding 1): weights [cin][cout][3][3][3]; out 2D x 2H x 2W.
std::vector<float> deconv3d(const std::vector<float>& in, int cin, int d, int h, int w,
                            const std::vector<float>& weights, const std::vector<float>& bias, int cout,
                            const std::vector<float>* residual, bool relu);

// PSMNet's concatenation cost volume: 2C x D x H x W, zero where x < d.
std::vector<float> cost_volume(const std::vector<float>& left, const std::vector<float>& right, int c, int disparities,
                               int h, int w);

// AvgPool2d(k, stride k), floor mode.
std::vector<float> avg_pool(const std::vector<float>& in, int c, int h, int w, int k);

// One axis of PyTorch's linear interpolation (aten/src/ATen/native/UpSample.h) for output index dst of a
// resize in -> out, in float as PyTorch computes it for float tensors: area_pixel_compute_scale,
// area_pixel_compute_source_index, then guard_index_and_lambda; equal sizes copy. out = l0 in[i0] + l1 in[i1].
struct LinearTap {
  int i0, i1;
  float l0, l1;
};
LinearTap linear_tap(int dst, int in, int out, bool align_corners);

// F.interpolate(mode="bilinear") to out_h x out_w.
std::vector<float> upsample_bilinear(const std::vector<float>& in, int c, int h, int w, int out_h, int out_w,
                                     bool align_corners);

// BGR bytes -> RGB / 255, ImageNet mean/std, zero-padded on top to hp rows and on the right to wp columns.
std::vector<float> preprocess(const std::vector<std::uint8_t>& bgr, int h, int w, int hp, int wp);

// The regression head: trilinear upsample of a d4 x h4 x w4 cost to 4x each, softmax over disparity,
// sum_d d * p, cropped to rows [top_pad, top_pad + out_h) and columns [0, out_w). confidence: max p.
void disparity_regression(const std::vector<float>& cost, int d4, int h4, int w4, bool align_corners, int top_pad,
                          int out_h, int out_w, std::vector<float>& disparity, std::vector<float>& confidence);

// kernels/peak.cl's value for work-item `id`: nacc float16 chains acc = fma(acc, a, b) for iters rounds,
// starting at id * 1e-3 + k, summed.
float fma_peak(int id, int iters, float a, float b, int nacc);

}  // namespace psmnet::selftest
