// Conv2d against a naive C++ reference (double accumulation) on random data: every convolution shape
// PSMNet's feature extractor and SPP use, plus awkward sizes (cout and W not multiples of the tile, odd
// and tiny maps), every channel tile the kernel accepts, residual/ReLU, output into a channel slice of
// a bigger buffer, and shape errors.
#include <catch2/catch.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <string>

#include "ops/conv2d.hpp"
#include "psmnet/error.hpp"
#include "naive_conv2d.hpp"
#include "test_util.hpp"

using namespace psmnet;
using ops::Conv2d;
using ops::Conv2dSpec;
using ops::Conv2dTiles;

namespace {

using test::naive_conv2d;

// Tolerance. The kernel sums n = cin*k*k products (+ bias, + residual) in float32 with FMAs, in an
// order that differs from the reference's (double). Each rounding contributes at most u = 2^-24 times a
// partial sum, and for random data the errors add like a random walk: about u * sqrt(n) * |partial sum|,
// i.e. ~1e-5 for n = 1152 (128*9) and a few 1e-5 for n = 2880 (320*9), where |out| reaches ~70.
// The bound 2e-5 * (1 + max|ref|) is 5x tighter than the 1e-4 budget; the worst case measured here uses
// 7% of it (1e-4 error at max|ref| 70), while one missing or misplaced product (|x*w| ~ 0.25 on average
// for uniform [-1, 1] data, and many outputs affected) exceeds it by orders of magnitude.
constexpr double kRelTol = 2e-5;

struct Case {
  Conv2dSpec spec;
  int h = 1, w = 1;
  bool residual = false;
  Conv2dTiles tiles{};
};

std::string describe(const Case& c) {
  const auto& s = c.spec;
  return std::to_string(s.cin) + "->" + std::to_string(s.cout) + " k" + std::to_string(s.kernel) + " s" +
         std::to_string(s.stride) + " d" + std::to_string(s.dilation) + " p" + std::to_string(s.pad) +
         (s.relu ? " relu" : "") + (c.residual ? " +res" : "") + " at " + std::to_string(c.h) + "x" +
         std::to_string(c.w) + " tile co" + std::to_string(c.tiles.co) + " px" + std::to_string(c.tiles.px);
}

// Runs one case on the device and compares with the reference.
void check_case(const Case& c, std::uint32_t seed) {
  auto& rt = test::runtime();
  const Conv2dSpec& s = c.spec;
  const std::size_t kk = std::size_t(s.kernel) * s.kernel;
  auto w = test::random_vector(std::size_t(s.cout) * s.cin * kk, seed);
  auto b = test::random_vector(s.cout, seed + 1, -0.5f, 0.5f);  // nonzero bias
  auto x = test::random_vector(std::size_t(s.cin) * c.h * c.w, seed + 2);
  Conv2d conv(rt, s, w, b, c.tiles);
  const int ho = conv.out_size(c.h), wo = conv.out_size(c.w);
  std::vector<float> r;
  if (c.residual) r = test::random_vector(std::size_t(s.cout) * ho * wo, seed + 3);
  auto in = test::to_device(x, s.cin, 1, c.h, c.w);
  auto out = test::to_device(std::vector<float>(std::size_t(s.cout) * ho * wo, std::nanf("")), s.cout, 1, ho, wo);
  test::DeviceTensor res;
  if (c.residual) {
    res = test::to_device(r, s.cout, 1, ho, wo);
  }
  conv.run(rt, in.view, out.view, c.residual ? &res.view : nullptr, "test");
  auto got = test::from_device(out.view);
  auto want = naive_conv2d(s, x, c.h, c.w, w, b, c.residual ? &r : nullptr, ho, wo);
  auto d = test::compare(got, want);
  INFO(describe(c) << " (tile used co" << conv.tiles().co << " px" << conv.tiles().px << "): max err " << d.max_abs
                   << ", mean err " << d.mean_abs << ", max |ref| " << d.max_ref);
  CHECK(d.max_abs <= kRelTol * (1.0 + d.max_ref));
}

Conv2dSpec spec(int cin, int cout, int k, int stride, int dil, int pad, bool relu) {
  Conv2dSpec s;
  s.cin = cin;
  s.cout = cout;
  s.kernel = k;
  s.stride = stride;
  s.dilation = dil;
  s.pad = pad;
  s.relu = relu;
  return s;
}

}  // namespace

TEST_CASE("conv2d output size and FLOPs follow PyTorch", "[conv2d]") {
  auto& rt = test::runtime();
  Conv2d c3(rt, spec(3, 32, 3, 2, 1, 1, true), std::vector<float>(32 * 3 * 9), std::vector<float>(32));
  CHECK(c3.out_size(256) == 128);
  CHECK(c3.out_size(255) == 128);
  CHECK(c3.out_size(1) == 1);
  CHECK(c3.flops(128, 256) == 2.0 * 3 * 9 * 32 * 128 * 256);
  CHECK(c3.spec().cout == 32);
  // Padded layout: 32 output channels fill 2 float16 blocks exactly on CPU.
  CHECK(c3.weight_bytes() >= (32 * 3 * 9 + 32) * sizeof(float));
  Conv2d d2(rt, spec(8, 8, 3, 1, 2, 2, false), std::vector<float>(8 * 8 * 9), std::vector<float>(8));
  CHECK(d2.out_size(7) == 7);
  Conv2d p0(rt, spec(4, 4, 3, 1, 2, 0, false), std::vector<float>(4 * 4 * 9), std::vector<float>(4));
  CHECK(p0.out_size(5) == 1);
  CHECK(p0.out_size(4) == 0);  // smaller than the dilated kernel: run() rejects it
  Conv2d k1(rt, spec(32, 64, 1, 2, 1, 0, false), std::vector<float>(64 * 32), std::vector<float>(64));
  CHECK(k1.out_size(17) == 9);
  CHECK(k1.flops(9, 9) == 2.0 * 32 * 64 * 81);
}

TEST_CASE("conv2d matches the reference on every PSMNet shape", "[conv2d][kernel]") {
  // (spec, spatial size): the spatial sizes are shrunk from the real ones (odd, not tile multiples)
  // to keep the run short; the channel counts, kernels, strides and dilations are PSMNet's. Widths are
  // at least 27 so that, with 8-pixel tiles, some tiles take the interior (unchecked) path and others
  // the border path.
  const Case cases[] = {
      {spec(3, 32, 3, 2, 1, 1, true), 33, 61},            // firstconv 1: 3->32 3x3 s2
      {spec(32, 32, 3, 1, 1, 1, true), 17, 31},           // firstconv 2/3, layer1 conv1
      {spec(32, 32, 3, 1, 1, 1, true), 17, 31, true},     // layer1 conv2 + identity residual
      {spec(32, 64, 3, 2, 1, 1, true), 17, 31},           // layer2 first conv 3x3 s2
      {spec(32, 64, 1, 2, 1, 0, false), 17, 31},          // layer2 downsample 1x1 s2
      {spec(64, 64, 3, 1, 1, 1, false), 9, 29, true},     // layer2 conv2 + downsample residual
      {spec(64, 128, 3, 1, 1, 1, true), 9, 29},           // layer3 first conv
      {spec(64, 128, 1, 1, 1, 0, false), 9, 29},          // layer3 downsample 1x1 s1
      {spec(128, 128, 3, 1, 1, 1, false), 9, 29, true},   // layer3 conv2 + residual
      {spec(128, 128, 3, 1, 2, 2, true), 9, 37},          // layer4 dilation 2
      {spec(128, 128, 3, 1, 2, 2, false), 9, 37, true},   // layer4 conv2 + residual
      {spec(128, 32, 1, 1, 1, 0, true), 1, 4},            // SPP branch on a 1x4 map
      {spec(128, 32, 1, 1, 1, 0, true), 2, 8},            // SPP branch 2x8
      {spec(128, 32, 1, 1, 1, 0, true), 4, 16},           // SPP branch 4x16
      {spec(320, 128, 3, 1, 1, 1, true), 6, 27},          // lastconv 3x3 on the concatenation
      {spec(128, 32, 1, 1, 1, 0, false), 6, 11},          // lastconv 1x1
  };
  std::uint32_t seed = 100;
  for (const auto& c : cases) check_case(c, seed += 10);
}

// Each distinct (tile, kernel, stride, dilation) is one kernel build (~0.6 s cold in PoCL), so the
// cases below reuse a small set of builds and vary everything that is a run-time argument freely.
struct KSD {
  int k, s, d;
};

TEST_CASE("conv2d matches the reference on awkward sizes", "[conv2d][kernel]") {
  const KSD ksd = GENERATE(values<KSD>({{3, 1, 1}, {3, 1, 2}, {3, 2, 1}, {3, 2, 2}, {1, 1, 1}, {1, 2, 1}}));
  // cout 13 and 33: not multiples of the default tiles (16 and 32 channels on CPU).
  const auto cio = GENERATE(std::make_pair(3, 13), std::make_pair(5, 33), std::make_pair(32, 13));
  // Odd maps, maps narrower than the pixel tile, a single pixel.
  const auto hw = GENERATE(std::make_pair(7, 11), std::make_pair(1, 4), std::make_pair(17, 29), std::make_pair(1, 1),
                           std::make_pair(2, 3));
  const bool residual = GENERATE(false, true);
  const int pad = ksd.k == 3 ? ksd.d : 0;
  Case c{spec(cio.first, cio.second, ksd.k, ksd.s, ksd.d, pad, !residual), hw.first, hw.second, residual};
  check_case(c, 7u + std::uint32_t(cio.second * 131 + hw.second * 7 + hw.first));
  // ReLU together with the residual (ReLU must come after the add) on one map size.
  if (residual && hw.first == 7) {
    c.spec.relu = true;
    check_case(c, 99u);
  }
}

TEST_CASE("conv2d with a single output channel", "[conv2d][kernel]") {
  const KSD ksd = GENERATE(values<KSD>({{3, 1, 1}, {1, 1, 1}}));
  const auto hw = GENERATE(std::make_pair(7, 11), std::make_pair(1, 4), std::make_pair(17, 29));
  const bool residual = GENERATE(false, true);
  check_case({spec(32, 1, ksd.k, ksd.s, ksd.d, ksd.k == 3 ? 1 : 0, true), hw.first, hw.second, residual}, 5);
}

TEST_CASE("conv2d is correct for every register tile", "[conv2d][kernel][oclgrind]") {
  // Every channel-vector width the kernel accepts, with pixel tiles of 1, 2, 3, 5 and 16 (vector and
  // scalar epilogues, tiles wider than the map).
  const Conv2dTiles t = GENERATE(values<Conv2dTiles>({{1, 3}, {2, 1}, {4, 16}, {8, 5}, {16, 2}, {32, 3}}));
  check_case({spec(5, 33, 3, 1, 1, 1, true), 7, 19, true, t}, 11);
  check_case({spec(6, 13, 3, 2, 2, 2, false), 9, 23, false, t}, 12);
  if (t.co == 4 || t.co == 32) check_case({spec(7, 9, 1, 1, 1, 0, true), 3, 21, false, t}, 13);
}

TEST_CASE("conv2d writes into a channel slice of a bigger tensor and nowhere else", "[conv2d][kernel]") {
  auto& rt = test::runtime();
  const Conv2dSpec s = spec(32, 13, 3, 1, 1, 1, true);
  const int H = 7, W = 11, total_c = 40, c0 = 17;  // write channels 17..29 of a 40-channel tensor
  auto w = test::random_vector(std::size_t(13) * 32 * 9, 1);
  auto b = test::random_vector(13, 2);
  auto x = test::random_vector(std::size_t(32) * H * W, 3);
  auto r = test::random_vector(std::size_t(13) * H * W, 4);
  Conv2d conv(rt, s, w, b);

  // The input and residual also sit at offsets inside bigger buffers.
  std::vector<float> in_buf(37 + x.size(), 0.f);
  std::copy(x.begin(), x.end(), in_buf.begin() + 37);
  auto in = test::to_device(in_buf, 1, 1, 1, int(in_buf.size()));
  TensorView in_view{&in.buffer, 37, 32, 1, H, W};
  std::vector<float> res_buf(5 + r.size(), 0.f);
  std::copy(r.begin(), r.end(), res_buf.begin() + 5);
  auto res = test::to_device(res_buf, 1, 1, 1, int(res_buf.size()));
  TensorView res_view{&res.buffer, 5, 13, 1, H, W};

  const test::SentinelSlice out(total_c, c0, 13, H, W);
  conv.run(rt, in_view, out.view, &res_view, "slice");
  auto d = test::compare(out.slice(), naive_conv2d(s, x, H, W, w, b, &r, H, W));
  INFO("max err " << d.max_abs << ", max |ref| " << d.max_ref);
  CHECK(d.max_abs <= kRelTol * (1.0 + d.max_ref));
  CHECK(out.touched_outside() == 0);
}

TEST_CASE("conv2d adds the residual in place when it is the output itself", "[conv2d][kernel]") {
  auto& rt = test::runtime();
  const Conv2dSpec s = spec(8, 33, 3, 1, 1, 1, true);
  const int H = 7, W = 19;
  auto w = test::random_vector(std::size_t(33) * 8 * 9, 21);
  auto b = test::random_vector(33, 22);
  auto x = test::random_vector(std::size_t(8) * H * W, 23);
  auto r = test::random_vector(std::size_t(33) * H * W, 24);
  Conv2d conv(rt, s, w, b);
  auto in = test::to_device(x, 8, 1, H, W);
  auto out = test::to_device(r, 33, 1, H, W);
  conv.run(rt, in.view, out.view, &out.view, "in-place");
  auto d = test::compare(test::from_device(out.view), naive_conv2d(s, x, H, W, w, b, &r, H, W));
  INFO("max err " << d.max_abs << ", max |ref| " << d.max_ref);
  CHECK(d.max_abs <= kRelTol * (1.0 + d.max_ref));
}

TEST_CASE("conv2d rejects bad sizes and shapes with InvalidArgument", "[conv2d]") {
  auto& rt = test::runtime();
  auto is_invalid = [](const Error& e) { return e.code() == ErrorCode::InvalidArgument; };
  using Catch::Predicate;
  const Conv2dSpec s = spec(4, 6, 3, 1, 1, 1, false);
  std::vector<float> w(6 * 4 * 9), b(6);

  // Constructor: weight/bias counts, kernel size, strides, tiles.
  CHECK_THROWS_MATCHES(Conv2d(rt, s, std::vector<float>(10), b), Error, Predicate<Error>(is_invalid));
  CHECK_THROWS_MATCHES(Conv2d(rt, s, w, std::vector<float>(5)), Error, Predicate<Error>(is_invalid));
  CHECK_THROWS_MATCHES(Conv2d(rt, spec(4, 6, 5, 1, 1, 2, false), std::vector<float>(6 * 4 * 25), b), Error,
                       Predicate<Error>(is_invalid));
  CHECK_THROWS_MATCHES(Conv2d(rt, spec(4, 6, 3, 0, 1, 1, false), w, b), Error, Predicate<Error>(is_invalid));
  CHECK_THROWS_MATCHES(Conv2d(rt, spec(0, 6, 3, 1, 1, 1, false), std::vector<float>(), b), Error,
                       Predicate<Error>(is_invalid));
  CHECK_THROWS_MATCHES(Conv2d(rt, s, w, b, Conv2dTiles{3, 4}), Error, Predicate<Error>(is_invalid));

  Conv2d conv(rt, s, w, b);
  auto in = test::device_zeros(4, 1, 5, 7);
  auto out = test::device_zeros(6, 1, 5, 7);
  auto wrong_cin = test::device_zeros(3, 1, 5, 7);
  auto wrong_hw = test::device_zeros(6, 1, 5, 6);
  auto small = test::device_zeros(6, 1, 4, 7);
  CHECK_NOTHROW(conv.validate(in.view, out.view, nullptr, "ok"));
  CHECK_THROWS_MATCHES(conv.validate(wrong_cin.view, out.view, nullptr, "layer_x"), Error, Predicate<Error>(is_invalid));
  CHECK_THROWS_WITH(conv.validate(wrong_cin.view, out.view, nullptr, "layer_x"),
                    Catch::Contains("layer_x") && Catch::Contains("3x1x5x7") && Catch::Contains("4x1x5x7"));
  CHECK_THROWS_WITH(conv.validate(in.view, wrong_hw.view, nullptr, "layer_y"),
                    Catch::Contains("layer_y") && Catch::Contains("6x1x5x7") && Catch::Contains("6x1x5x6"));
  CHECK_THROWS_MATCHES(conv.validate(in.view, out.view, &wrong_hw.view, "res"), Error, Predicate<Error>(is_invalid));
  // A view that runs past its buffer, and an output overlapping the input.
  TensorView past = out.view;
  past.offset = 1;
  CHECK_THROWS_MATCHES(conv.validate(in.view, past, nullptr, "past"), Error, Predicate<Error>(is_invalid));
  auto both = test::device_zeros(10, 1, 5, 7);
  TensorView in_part{&both.buffer, 0, 4, 1, 5, 7}, out_part{&both.buffer, 2 * 35, 6, 1, 5, 7};
  CHECK_THROWS_MATCHES(conv.validate(in_part, out_part, nullptr, "overlap"), Error, Predicate<Error>(is_invalid));
  TensorView out_after{&both.buffer, 4 * 35, 6, 1, 5, 7};
  CHECK_NOTHROW(conv.validate(in_part, out_after, nullptr, "disjoint"));
  // The residual may be the output itself, but not a shifted view of it.
  auto big = test::device_zeros(7, 1, 5, 7);
  TensorView out_a{&big.buffer, 0, 6, 1, 5, 7}, out_b{&big.buffer, 35, 6, 1, 5, 7};
  CHECK_NOTHROW(conv.validate(in.view, out_a, &out_a, "in-place"));
  CHECK_THROWS_MATCHES(conv.validate(in.view, out_a, &out_b, "shifted"), Error, Predicate<Error>(is_invalid));
  // Input smaller than the dilated kernel (no output pixel).
  Conv2d p0(rt, spec(4, 6, 3, 1, 2, 0, false), w, b);
  auto tiny_in = test::device_zeros(4, 1, 4, 7);
  CHECK_THROWS_MATCHES(p0.validate(tiny_in.view, small.view, nullptr, "tiny"), Error, Predicate<Error>(is_invalid));
  test::runtime().finish();
}

