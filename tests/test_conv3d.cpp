// Conv3d (kernels/conv3d.cl) against a naive double-precision C++ reference, on random data.
//
// Tolerance: the kernel accumulates n = cin * 27 float32 products with fma; the reference sums in double.
// Weights are scaled by 1 / sqrt(cin * 27) (as a trained, BN-folded layer roughly is) so outputs are O(1),
// and the float32 rounding error of such a sum grows like sqrt(n) * 2^-24 * |partial sums|: for n = 864
// about 2e-6 here; measured at most 3.5e-6 with max |ref| 1.7, i.e. 1.3e-6 x (1 + max |ref|).
// kTol = 1e-5 x (1 + max |ref|) leaves an ~8x margin, is 10x tighter than 1e-4, and is far below any
// indexing mistake (a wrong tap or channel moves outputs by ~0.1).
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iterator>
#include <string>
#include <vector>

#include "ops/conv3d.hpp"
#include "psmnet/error.hpp"
#include "naive_conv3d.hpp"
#include "test_util.hpp"

using namespace psmnet;

namespace {

constexpr double kTol = 1e-5;

using test::naive_conv3d;
using test::naive_cost_volume;
using test::Vol;

std::vector<float> random_weights(int cout, int cin, std::uint32_t seed) {
  const float s = 1.f / std::sqrt(float(cin * 27));
  return test::random_vector(std::size_t(cout) * cin * 27, seed, -s, s);
}

struct Case {
  int cin, cout, d, h, w, stride;
  bool residual, relu;
  int tco = 0, tw = 0, nv = 1;  // channel-vector tiles; tco 0: the host's defaults
  int xrows = 0;                // > 0: W-vector tiles with tco channels x xrows rows
  int xplanes = 1;              // W-vector tiles: output planes per work-item
};

std::string describe(const ops::Conv3dSpec& s, int d, int h, int w, bool residual, const ops::Conv3dTiles& t) {
  char buf[200];
  std::snprintf(buf, sizeof buf,
                "cin %d cout %d in %dx%dx%d stride %d residual %d relu %d tiles: along_w %d co %d vectors %d w %d "
                "rows %d planes %d",
                s.cin, s.cout, d, h, w, s.stride, residual, s.relu, t.along_w, t.co, t.vectors, t.w, t.rows, t.planes);
  return buf;
}

}  // namespace

TEST_CASE("conv3d matches a naive reference", "[conv3d][kernel][oclgrind]") {
  auto& rt = test::runtime();
  // Most cases fuse residual + ReLU; each kernel variant also runs once without. Cases share build
  // options where they can: every distinct option set is a PoCL build (~0.8 s), which dominates the time.
  const Case cases[] = {
      // Default tiles (C-vec unless said).
      {3, 13, 5, 7, 9, 1, true, true},          // one float16 (13 of 16 lanes used)
      {32, 32, 5, 7, 9, 1, true, true},         // 2 x float16
      {3, 32, 1, 1, 1, 1, true, true},
      {5, 20, 4, 6, 37, 1, false, false},       // interior rows take the unchecked load path
      {3, 1, 3, 5, 6, 2, true, true},           // stride 2, a scalar "vector"
      {32, 13, 3, 5, 6, 2, true, true},
      {3, 13, 1, 1, 1, 2, true, true},
      {32, 32, 5, 7, 9, 2, true, true},
      {5, 20, 3, 4, 37, 2, true, true},
      {5, 64, 3, 5, 11, 2, false, false},       // stride 2, cout 64: 4 x float16 x 4 voxels
      // Non-default channel-vector tiles: remainders in channels and W.
      {3, 13, 5, 7, 9, 1, true, true, 4, 3},
      {32, 13, 3, 5, 6, 2, true, true, 8, 5},
      {3, 32, 3, 5, 6, 1, true, true, 1, 1},
      {3, 2, 3, 5, 9, 2, true, true, 2, 4},
      {3, 13, 3, 5, 9, 1, true, true, 4, 5, 3},  // several vectors per tile, the last one partly padding
      {5, 20, 3, 4, 37, 2, true, true, 8, 8, 2},
      // The W-vector kernel (default for cout <= 4 at stride 1, two blocks of 16 per work-item): blocks at
      // the left edge, inside, exactly at the right edge, partial, and both edges at once; rows not a
      // multiple of the row tile.
      {32, 1, 3, 5, 48, 1, true, true},         // pairs: left edge, then checked (partial)
      {32, 1, 5, 7, 9, 1, true, true},          // one partial block
      {3, 4, 2, 7, 80, 1, true, true},          // left edge, interior, checked
      {3, 2, 2, 3, 64, 1, false, false},        // left edge, right edge
      {32, 1, 3, 5, 48, 1, true, true, 1, 0, 1, 4},  // one block per work-item: left edge, interior, right edge
      {3, 4, 2, 7, 40, 1, true, true, 4, 0, 1, 4},   // one block: left edge, interior, partial
      {3, 3, 2, 5, 16, 1, true, true, 2, 0, 1, 3},  // one block touching both edges; channel remainder
      {3, 1, 3, 4, 17, 1, true, true, 1, 0, 1, 1},
      {5, 3, 3, 9, 5, 1, true, true, 4, 0, 1, 8},
      // Several output planes per work-item: chunks that divide D, a partial last chunk, one chunk > D.
      {32, 1, 6, 5, 48, 1, true, true, 1, 0, 1, 4, 3},
      {32, 1, 7, 5, 20, 1, true, true, 1, 0, 1, 2, 4},
      {3, 2, 3, 7, 17, 1, false, false, 2, 0, 1, 3, 8},
      // Two float16 blocks per work-item: left edge + generic, left + right edge, left, interior and
      // generic, all generic; one past two blocks (left edge, then generic).
      {32, 1, 3, 5, 48, 1, true, true, 1, 0, 2, 4, 2},
      {32, 1, 3, 5, 64, 1, true, true, 1, 0, 2, 4, 8},
      {3, 2, 4, 6, 100, 1, false, false, 2, 0, 2, 3, 3},
      {32, 1, 3, 7, 9, 1, true, true, 1, 0, 2, 2, 4},
      {3, 3, 2, 5, 33, 1, true, true, 4, 0, 2, 1, 1},
  };
  for (const Case& k : cases) {
    ops::Conv3dSpec spec{k.cin, k.cout, k.stride, k.relu};
    auto w = random_weights(k.cout, k.cin, 11 + k.cin);
    auto b = test::random_vector(k.cout, 12 + k.cout);
    ops::Conv3d conv(rt, spec, w, b);
    if (k.xrows) {
      ops::Conv3dTiles t;
      t.along_w = true;
      t.co = k.tco;
      t.rows = k.xrows;
      t.planes = k.xplanes;
      t.vectors = k.nv;
      conv.set_tiles(rt, t);
    } else if (k.tco) {
      conv.set_tiles(rt, {false, k.tco, k.nv, k.tw});
    }
    INFO(describe(spec, k.d, k.h, k.w, k.residual, conv.tiles()));
    const Vol iv{k.cin, k.d, k.h, k.w};
    auto in = test::random_vector(iv.size(), 13 + k.d);
    const int od = conv.out_size(k.d), oh = conv.out_size(k.h), ow = conv.out_size(k.w);
    auto res = test::random_vector(std::size_t(k.cout) * od * oh * ow, 14);
    Vol ov{};
    auto want = naive_conv3d(in, iv, w, b, k.cout, k.stride, k.residual ? &res : nullptr, k.relu, &ov);
    REQUIRE((ov.d == od && ov.h == oh && ov.w == ow));

    auto din = test::to_device(in, k.cin, k.d, k.h, k.w);
    auto dres = test::to_device(res, k.cout, od, oh, ow);
    auto dout = test::device_zeros(k.cout, od, oh, ow);
    conv.run(rt, din.view, dout.view, k.residual ? &dres.view : nullptr, "conv3d test");
    auto diff = test::compare(test::from_device(dout.view), want);
    INFO("max abs " << diff.max_abs << " max |ref| " << diff.max_ref);
    CHECK(diff.max_abs <= kTol * (1 + diff.max_ref));
  }
}

TEST_CASE("conv3d reads and writes channel slices of bigger buffers and leaves the rest alone", "[conv3d][kernel]") {
  auto& rt = test::runtime();
  const int cin = 3, cout = 13, d = 3, h = 5, w = 6;
  ops::Conv3d conv(rt, {cin, cout, 1, true}, random_weights(cout, cin, 21), test::random_vector(cout, 22));
  const int vol = d * h * w;
  // Input is channels 2..4 of an 8-channel tensor; residual and output are channels 3..15 of a 20-channel one.
  auto big_in = test::random_vector(std::size_t(8) * vol, 23);
  auto big_out = std::vector<float>(std::size_t(20) * vol, 1234.5f);
  auto big_res = test::random_vector(std::size_t(20) * vol, 24);
  std::vector<float> in(big_in.begin() + 2 * vol, big_in.begin() + 5 * vol);
  std::vector<float> res(big_res.begin() + 3 * vol, big_res.begin() + 16 * vol);
  auto w_ = random_weights(cout, cin, 21);
  auto want = naive_conv3d(in, {cin, d, h, w}, w_, test::random_vector(cout, 22), cout, 1, &res, true);

  auto din = test::to_device(big_in, 8, d, h, w);
  auto dout = test::to_device(big_out, 20, d, h, w);
  auto dres = test::to_device(big_res, 20, d, h, w);
  TensorView in_v{&din.buffer, 2 * vol, cin, d, h, w};
  TensorView out_v{&dout.buffer, 3 * vol, cout, d, h, w};
  TensorView res_v{&dres.buffer, 3 * vol, cout, d, h, w};
  conv.run(rt, in_v, out_v, &res_v, "conv3d slice");
  auto got = test::from_device(dout.view);
  std::vector<float> slice(got.begin() + 3 * vol, got.begin() + 16 * vol);
  auto diff = test::compare(slice, want);
  CHECK(diff.max_abs <= kTol * (1 + diff.max_ref));
  bool untouched = true;
  for (int i = 0; i < 20 * vol; ++i)
    if ((i < 3 * vol || i >= 16 * vol) && got[i] != 1234.5f) untouched = false;
  CHECK(untouched);

  // The residual may be the output itself (an in-place "+= conv(x)").
  auto dacc = test::to_device(res, cout, d, h, w);
  conv.run(rt, in_v, dacc.view, &dacc.view, "conv3d in-place residual");
  diff = test::compare(test::from_device(dacc.view), want);
  CHECK(diff.max_abs <= kTol * (1 + diff.max_ref));
}

TEST_CASE("conv3d on the implicit cost volume matches cost volume construction + conv", "[conv3d][kernel][oclgrind]") {
  auto& rt = test::runtime();
  struct CvCase {
    int c, cout, disp, h, w;
    int tco = 0, tw = 0;
  };
  const CvCase cases[] = {
      {5, 13, 3, 4, 6},
      {5, 13, 7, 4, 6},          // x < d for most x at the larger disparities
      {5, 13, 12, 3, 20},        // whole row segments at x < d (skipped) next to partly visible ones
      {32, 32, 7, 3, 10},
      {5, 1, 7, 5, 26},          // interior rows (unchecked loads) next to x < d ones; cout 1 keeps a
                                 // channel-vector copy of the weights for this entry point
      {5, 32, 3, 4, 11, 4, 3},   // non-default tiles
  };
  for (const CvCase& k : cases) {
    INFO("C " << k.c << " cout " << k.cout << " disparities " << k.disp << " H " << k.h << " W " << k.w << " tiles "
              << k.tco << " x " << k.tw);
    const int cin = 2 * k.c;
    auto w = random_weights(k.cout, cin, 31 + k.c);
    auto b = test::random_vector(k.cout, 32);
    ops::Conv3d conv(rt, {cin, k.cout, 1, true}, w, b);
    if (k.tco) conv.set_tiles(rt, {false, k.tco, 1, k.tw});
    // Left and right features live in one buffer (as a feature net writing both would leave them).
    const int fs = k.c * k.h * k.w;
    auto feats = test::random_vector(std::size_t(2 * fs), 33 + k.disp);
    std::vector<float> left(feats.begin(), feats.begin() + fs), right(feats.begin() + fs, feats.end());
    auto cost = naive_cost_volume(left, right, k.c, k.disp, k.h, k.w);
    auto want = naive_conv3d(cost, {cin, k.disp, k.h, k.w}, w, b, k.cout, 1, nullptr, true);

    auto dfeat = test::to_device(feats, 2 * k.c, 1, k.h, k.w);
    TensorView lv{&dfeat.buffer, 0, k.c, 1, k.h, k.w}, rv{&dfeat.buffer, fs, k.c, 1, k.h, k.w};
    auto dout = test::device_zeros(k.cout, k.disp, k.h, k.w);
    conv.run_cost_volume(rt, lv, rv, k.disp, dout.view, "cost volume conv");
    auto diff = test::compare(test::from_device(dout.view), want);
    INFO("max abs " << diff.max_abs << " max |ref| " << diff.max_ref);
    CHECK(diff.max_abs <= kTol * (1 + diff.max_ref));
  }
}

// fp16 storage: input, residual and output held as half. The reference gets the same half-rounded input
// and residual (weights stay float); the output's own rounding is test::half_output_ratio's bound.
static void check_half_case(ocl::Runtime& rt, const Case& k) {
  ops::Conv3dSpec spec{k.cin, k.cout, k.stride, k.relu, Storage::Half, Storage::Half};
  auto w = random_weights(k.cout, k.cin, 11 + k.cin);
  auto b = test::random_vector(k.cout, 12 + k.cout);
  ops::Conv3d conv(rt, spec, w, b);
  INFO(describe(spec, k.d, k.h, k.w, k.residual, conv.tiles()));
  const Vol iv{k.cin, k.d, k.h, k.w};
  auto in = test::rounded_to_half(test::random_vector(iv.size(), 13 + k.d));
  const int od = conv.out_size(k.d), oh = conv.out_size(k.h), ow = conv.out_size(k.w);
  auto res = test::rounded_to_half(test::random_vector(std::size_t(k.cout) * od * oh * ow, 14));
  Vol ov{};
  auto want = naive_conv3d(in, iv, w, b, k.cout, k.stride, k.residual ? &res : nullptr, k.relu, &ov);
  auto din = test::to_device_half(in, k.cin, k.d, k.h, k.w);
  auto dres = test::to_device_half(res, k.cout, od, oh, ow);
  auto dout = test::device_zeros_half(k.cout, od, oh, ow);
  conv.validate(din.view, dout.view, k.residual ? &dres.view : nullptr, "conv3d fp16 test");
  conv.run(rt, din.view, dout.view, k.residual ? &dres.view : nullptr, "conv3d fp16 test");
  const auto got = test::from_device(dout.view);
  const double ratio = test::half_output_ratio(got, want, kTol * (1 + test::compare(got, want).max_ref));
  INFO("worst |d| / tolerance " << ratio);
  CHECK(ratio <= 1.0);
}

TEST_CASE("conv3d with fp16 storage under the checker: one small case", "[conv3d][kernel][fp16][oclgrind]") {
  check_half_case(test::runtime(), {3, 13, 3, 4, 9, 1, true, true});
}

TEST_CASE("conv3d with fp16 storage matches the naive reference on half-rounded inputs", "[conv3d][kernel][fp16]") {
  auto& rt = test::runtime();
  const Case cases[] = {
      {3, 13, 5, 7, 9, 1, true, true},    // channel vectors, stride 1, residual + ReLU
      {5, 20, 3, 4, 37, 2, false, false}, // stride 2, no epilogue extras
      {32, 1, 3, 5, 48, 1, true, true},   // the W-vector kernel: left edge, interior, right edge
      {3, 2, 2, 3, 20, 1, true, true},    // W-vector, partial block
  };
  for (const Case& k : cases) check_half_case(rt, k);
  // The implicit cost volume reads half features.
  const int c = 5, cout = 13, disp = 7, h = 4, wd = 6, cin = 2 * c;
  auto w = random_weights(cout, cin, 36);
  auto b = test::random_vector(cout, 32);
  ops::Conv3d conv(rt, {cin, cout, 1, true, Storage::Half, Storage::Half}, w, b);
  const int fs = c * h * wd;
  auto feats = test::rounded_to_half(test::random_vector(std::size_t(2 * fs), 40));
  std::vector<float> left(feats.begin(), feats.begin() + fs), right(feats.begin() + fs, feats.end());
  auto want = naive_conv3d(naive_cost_volume(left, right, c, disp, h, wd), {cin, disp, h, wd}, w, b, cout, 1, nullptr, true);
  auto dfeat = test::to_device_half(feats, 2 * c, 1, h, wd);
  TensorView lv{&dfeat.buffer, 0, c, 1, h, wd, Storage::Half}, rv{&dfeat.buffer, fs, c, 1, h, wd, Storage::Half};
  auto dout = test::device_zeros_half(cout, disp, h, wd);
  conv.validate_cost_volume(lv, rv, disp, dout.view, "cost volume conv fp16");
  conv.run_cost_volume(rt, lv, rv, disp, dout.view, "cost volume conv fp16");
  const auto got = test::from_device(dout.view);
  const double ratio = test::half_output_ratio(got, want, kTol * (1 + test::compare(got, want).max_ref));
  INFO("cost volume: worst |d| / tolerance " << ratio);
  CHECK(ratio <= 1.0);
}

TEST_CASE("conv3d refuses views stored otherwise than its spec says", "[conv3d][fp16]") {
  auto& rt = test::runtime();
  ops::Conv3d conv(rt, {3, 4, 1, false}, random_weights(4, 3, 1), test::random_vector(4, 2));
  auto in = test::device_zeros(3, 2, 3, 4);
  auto out = test::device_zeros_half(4, 2, 3, 4);
  test::expect_invalid([&] { conv.validate(in.view, out.view, nullptr, "mixed"); }, "output is stored as half, expected float");
  // A classifier's last conv: half input, float output and residual.
  ops::Conv3d head(rt, {3, 4, 1, false, Storage::Half, Storage::Float}, random_weights(4, 3, 1), test::random_vector(4, 2));
  auto in_half = test::device_zeros_half(3, 2, 3, 4);
  auto out_float = test::device_zeros(4, 2, 3, 4);
  auto res_half = test::device_zeros_half(4, 2, 3, 4);
  CHECK_NOTHROW(head.validate(in_half.view, out_float.view, &out_float.view, "in place"));
  test::expect_invalid([&] { head.validate(in_half.view, out_float.view, &res_half.view, "mixed"); },
                       "residual is stored as half, expected float");
  test::expect_invalid([&] { head.validate(in.view, out_float.view, nullptr, "mixed"); },
                       "input is stored as float, expected half");
}

// The classifiers' last conv with fp16 storage: half input, float output and residual (the costs the
// regression reads), on both kernels (32 -> 1 takes the W-vector one, 5 -> 20 the channel-vector one).
TEST_CASE("conv3d with a half input writes a float output: only the input is rounded", "[conv3d][kernel][fp16]") {
  auto& rt = test::runtime();
  const Case cases[] = {{32, 1, 3, 5, 20, 1, true, false}, {5, 20, 3, 4, 9, 1, true, true}};
  for (const Case& k : cases) {
    ops::Conv3dSpec spec{k.cin, k.cout, k.stride, k.relu, Storage::Half, Storage::Float};
    auto w = random_weights(k.cout, k.cin, 11 + k.cin);
    auto b = test::random_vector(k.cout, 12 + k.cout);
    ops::Conv3d conv(rt, spec, w, b);
    INFO(describe(spec, k.d, k.h, k.w, k.residual, conv.tiles()));
    const Vol iv{k.cin, k.d, k.h, k.w};
    auto in = test::rounded_to_half(test::random_vector(iv.size(), 13 + k.d));
    auto res = test::random_vector(std::size_t(k.cout) * k.d * k.h * k.w, 14);
    auto want = naive_conv3d(in, iv, w, b, k.cout, 1, &res, k.relu);
    // Input and output in one buffer, as in the arena: the float output after the half input.
    const std::size_t in_halves = (iv.size() + 63) / 64 * 64;
    cl::Buffer arena = rt.alloc(in_halves * 2 + want.size() * 4);
    const auto h = ops::halves_from_floats(in);
    rt.write(arena, 0, h.size() * 2, h.data());
    TensorView vin{&arena, 0, k.cin, k.d, k.h, k.w, Storage::Half};
    TensorView vout{&arena, int(in_halves / 2), k.cout, k.d, k.h, k.w, Storage::Float};
    auto dres = test::to_device(res, k.cout, k.d, k.h, k.w);
    conv.validate(vin, vout, &dres.view, "conv3d half -> float");
    conv.run(rt, vin, vout, &dres.view, "conv3d half -> float");
    auto diff = test::compare(test::from_device(vout), want);
    INFO("max abs " << diff.max_abs << " max |ref| " << diff.max_ref);
    CHECK(diff.max_abs <= kTol * (1 + diff.max_ref));
  }
}

TEST_CASE("conv3d rejects bad shapes, weights and tiles with InvalidArgument", "[conv3d]") {
  auto& rt = test::runtime();
  auto is_invalid = [](const Error& e) { return e.code() == ErrorCode::InvalidArgument; };
  const int cin = 4, cout = 3;
  auto w = random_weights(cout, cin, 41);
  auto b = test::random_vector(cout, 42);
  CHECK_THROWS_MATCHES(ops::Conv3d(rt, {cin, cout, 3, false}, w, b), Error, Catch::Predicate<Error>(is_invalid));
  CHECK_THROWS_MATCHES(ops::Conv3d(rt, {0, cout, 1, false}, w, b), Error, Catch::Predicate<Error>(is_invalid));
  CHECK_THROWS_MATCHES(ops::Conv3d(rt, {cin, cout, 1, false}, std::vector<float>(w.size() - 1), b), Error,
                       Catch::Predicate<Error>(is_invalid));
  CHECK_THROWS_MATCHES(ops::Conv3d(rt, {cin, cout, 1, false}, w, std::vector<float>(2)), Error,
                       Catch::Predicate<Error>(is_invalid));

  ops::Conv3d conv(rt, {cin, cout, 2, false}, w, b);
  CHECK_THROWS_MATCHES(conv.set_tiles(rt, {false, 3, 1, 8}), Error, Catch::Predicate<Error>(is_invalid));
  CHECK_THROWS_MATCHES(conv.set_tiles(rt, {false, 8, 1, 0}), Error, Catch::Predicate<Error>(is_invalid));
  CHECK_THROWS_MATCHES(conv.set_tiles(rt, {false, 8, 5, 8}), Error, Catch::Predicate<Error>(is_invalid));
  CHECK_THROWS_MATCHES(conv.set_tiles(rt, {true, 1, 1, 16, 4}), Error,
                       Catch::Predicate<Error>(is_invalid));  // along W needs stride 1
  CHECK(conv.out_size(5) == 3);
  CHECK(conv.out_size(6) == 3);
  CHECK(conv.flops(3, 4, 5) == 2.0 * cin * 27 * cout * 60);

  auto in = test::device_zeros(cin, 5, 6, 7);
  auto out = test::device_zeros(cout, 3, 3, 4);
  auto wrong_c = test::device_zeros(cin + 1, 5, 6, 7);
  auto wrong_out = test::device_zeros(cout, 3, 3, 3);
  CHECK_NOTHROW(conv.validate(in.view, out.view, nullptr, "ok"));
  CHECK_THROWS_WITH(conv.validate(wrong_c.view, out.view, nullptr, "dres0.conv1"),
                    Catch::Contains("dres0.conv1") && Catch::Contains("5x5x6x7"));
  CHECK_THROWS_MATCHES(conv.validate(in.view, wrong_out.view, nullptr, "l"), Error, Catch::Predicate<Error>(is_invalid));
  CHECK_THROWS_WITH(conv.validate(in.view, out.view, &wrong_out.view, "res"),
                    Catch::Contains("residual") && Catch::Contains("3x3x3x3") && Catch::Contains("3x3x3x4"));
  TensorView past_end = out.view;
  past_end.offset = 1;  // one float past the end of its buffer
  CHECK_THROWS_MATCHES(conv.validate(in.view, past_end, nullptr, "l"), Error, Catch::Predicate<Error>(is_invalid));
  TensorView no_buffer = out.view;
  no_buffer.buffer = nullptr;
  CHECK_THROWS_MATCHES(conv.validate(in.view, no_buffer, nullptr, "l"), Error, Catch::Predicate<Error>(is_invalid));
  // A residual overlapping the output must be exactly the output (in place), not shifted.
  auto two = test::device_zeros(2 * cout, 3, 3, 4);
  TensorView lo{&two.buffer, 0, cout, 3, 3, 4}, shifted{&two.buffer, 1, cout, 3, 3, 4};
  CHECK_NOTHROW(conv.validate(in.view, lo, &lo, "in place"));
  CHECK_THROWS_WITH(conv.validate(in.view, lo, &shifted, "shifted"), Catch::Contains("residual") && Catch::Contains("overlap"));
  // Output overlapping the input: the conv is not in-place.
  ops::Conv3d same(rt, {cin, cin, 1, false}, random_weights(cin, cin, 43), test::random_vector(cin, 44));
  CHECK_THROWS_WITH(same.validate(in.view, in.view, nullptr, "inplace"), Catch::Contains("overlap"));

  // Cost-volume entry point: stride 2 and odd cin are refused, and so are mismatched features/output.
  auto feat = test::device_zeros(2, 1, 6, 7);
  auto cvout = test::device_zeros(cout, 5, 6, 7);
  CHECK_THROWS_MATCHES(conv.validate_cost_volume(feat.view, feat.view, 5, cvout.view, "cv"), Error,
                       Catch::Predicate<Error>(is_invalid));
  ops::Conv3d cv(rt, {cin, cout, 1, false}, w, b);
  CHECK_NOTHROW(cv.validate_cost_volume(feat.view, feat.view, 5, cvout.view, "cv"));
  auto feat3 = test::device_zeros(3, 1, 6, 7);
  auto feat_w = test::device_zeros(2, 1, 6, 8);
  CHECK_THROWS_MATCHES(cv.validate_cost_volume(feat3.view, feat3.view, 5, cvout.view, "cv"), Error,
                       Catch::Predicate<Error>(is_invalid));
  CHECK_THROWS_WITH(cv.validate_cost_volume(feat.view, feat_w.view, 5, cvout.view, "cv"),
                    Catch::Contains("right features"));
  CHECK_THROWS_MATCHES(cv.validate_cost_volume(feat.view, feat.view, 4, cvout.view, "cv"), Error,
                       Catch::Predicate<Error>(is_invalid));
  CHECK_THROWS_MATCHES(cv.validate_cost_volume(feat.view, feat.view, 0, cvout.view, "cv"), Error,
                       Catch::Predicate<Error>(is_invalid));
  rt.finish();
}
