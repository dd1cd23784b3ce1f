// Deconv3d (kernels/deconv3d.cl, a gather by output parity) against a naive double-precision SCATTER
// implementation of ConvTranspose3d(k 3, s 2, pad 1, output_padding 1), on random data.
//
// Tolerance: each output sums at most cin * 8 float32 products (fma), the reference sums in double.
// Weights are scaled by 1 / sqrt(cin * 27) so outputs are O(1); measured max error 1e-6 with max |ref|
// 2.3, i.e. 3e-7 x (1 + max |ref|). kTol = 1e-5 x (1 + max |ref|) leaves a 30x margin and is far below
// any tap or parity mistake (those move outputs by ~0.1).
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iterator>
#include <vector>

#include "ops/deconv3d.hpp"
#include "psmnet/error.hpp"
#include "test_util.hpp"

using namespace psmnet;

namespace {

constexpr double kTol = 1e-5;

std::vector<float> random_weights(int cin, int cout, std::uint32_t seed) {
  const float s = 1.f / std::sqrt(float(cin * 27));
  return test::random_vector(std::size_t(cin) * cout * 27, seed, -s, s);
}

// The host reference (selftest's): PyTorch's scatter form. weights [cin][cout][3][3][3].
std::vector<float> naive_deconv3d(const std::vector<float>& in, int cin, int d, int h, int w,
                                  const std::vector<float>& wt, const std::vector<float>& b, int cout,
                                  const std::vector<float>* res, bool relu) {
  return selftest::deconv3d(in, cin, d, h, w, wt, b, cout, res, relu);
}

}  // namespace

TEST_CASE("deconv3d matches a naive scatter ConvTranspose3d", "[deconv3d][kernel][oclgrind]") {
  auto& rt = test::runtime();
  struct Case {
    int cin, cout, d, h, w;
    bool residual, relu;
    int tco = 0, tx = 0, nv = 1;  // tco 0: the host's defaults
  };
  // Most cases fuse residual + ReLU, one per tile runs without; cases share build options where they can
  // (each distinct option set is a PoCL build, ~0.7 s, which dominates the time).
  const Case cases[] = {
      {3, 13, 3, 5, 7, true, true},           // default: one float16, 13 of 16 lanes used
      {32, 32, 3, 5, 7, true, true},          // two channel groups
      {3, 32, 1, 1, 1, false, false},
      {5, 20, 2, 3, 19, false, false},        // interior rows take the unchecked load path
      {5, 1, 3, 5, 7, true, true},            // a scalar "vector"
      {32, 1, 1, 1, 1, true, true},
      {3, 13, 3, 5, 7, true, true, 4, 3},     // non-default tiles: remainders in channels and W
      {5, 7, 2, 3, 11, true, true, 16, 16},
      {3, 32, 2, 3, 5, true, true, 1, 1},
      {5, 20, 2, 3, 19, true, true, 8, 4, 3},  // several vectors per tile, the last one partly padding
      // The tuner's candidates: 2 x float16 of output channels, W not a multiple of the x tile.
      {8, 32, 2, 3, 19, true, true, 16, 4, 2},
      {8, 32, 2, 3, 19, true, true, 16, 5, 2},
      {8, 32, 2, 3, 19, true, true, 16, 6, 1},
  };
  for (const Case& k : cases) {
    INFO("cin " << k.cin << " cout " << k.cout << " in " << k.d << "x" << k.h << "x" << k.w << " residual "
                << k.residual << " relu " << k.relu << " tiles " << k.tco << " x " << k.tx << " x " << k.nv);
    auto w = random_weights(k.cin, k.cout, 51 + k.cin);
    auto b = test::random_vector(k.cout, 52 + k.cout);
    ops::Deconv3d deconv(rt, {k.cin, k.cout, k.relu}, w, b);
    if (k.tco) deconv.set_tiles(rt, {k.tco, k.nv, k.tx});
    auto in = test::random_vector(std::size_t(k.cin) * k.d * k.h * k.w, 53 + k.w);
    const int od = 2 * k.d, oh = 2 * k.h, ow = 2 * k.w;
    auto res = test::random_vector(std::size_t(k.cout) * od * oh * ow, 54);
    auto want = naive_deconv3d(in, k.cin, k.d, k.h, k.w, w, b, k.cout, k.residual ? &res : nullptr, k.relu);

    auto din = test::to_device(in, k.cin, k.d, k.h, k.w);
    auto dres = test::to_device(res, k.cout, od, oh, ow);
    auto dout = test::device_zeros(k.cout, od, oh, ow);
    deconv.run(rt, din.view, dout.view, k.residual ? &dres.view : nullptr, "deconv3d test");
    auto diff = test::compare(test::from_device(dout.view), want);
    INFO("max abs " << diff.max_abs << " max |ref| " << diff.max_ref);
    CHECK(diff.max_abs <= kTol * (1 + diff.max_ref));
  }
}

// fp16 storage: residual and output held as half, the input half or float (the hourglass's conv5 reads the
// float conv4); the reference gets the same half-rounded input and residual (weights stay float), and the
// output's own rounding is test::half_output_ratio's bound.
TEST_CASE("deconv3d with fp16 storage matches the naive reference on half-rounded inputs", "[deconv3d][kernel][fp16]") {
  auto& rt = test::runtime();
  struct Case {
    int cin, cout, d, h, w;
    bool residual, relu;
  };
  const Case cases[] = {{3, 13, 3, 5, 7, true, true}, {5, 20, 2, 3, 19, false, false}, {32, 1, 1, 2, 3, true, true}};
  for (const Case& k : cases)
  for (Storage in_storage : {Storage::Half, Storage::Float}) {
    INFO("cin " << k.cin << " cout " << k.cout << " in " << k.d << "x" << k.h << "x" << k.w << " input "
                << (in_storage == Storage::Half ? "half" : "float"));
    auto w = random_weights(k.cin, k.cout, 51 + k.cin);
    auto b = test::random_vector(k.cout, 52 + k.cout);
    ops::Deconv3d deconv(rt, {k.cin, k.cout, k.relu, in_storage, Storage::Half}, w, b);
    auto in = test::random_vector(std::size_t(k.cin) * k.d * k.h * k.w, 53 + k.w);
    if (in_storage == Storage::Half) in = test::rounded_to_half(in);
    const int od = 2 * k.d, oh = 2 * k.h, ow = 2 * k.w;
    auto res = test::rounded_to_half(test::random_vector(std::size_t(k.cout) * od * oh * ow, 54));
    auto want = naive_deconv3d(in, k.cin, k.d, k.h, k.w, w, b, k.cout, k.residual ? &res : nullptr, k.relu);
    auto din = in_storage == Storage::Half ? test::to_device_half(in, k.cin, k.d, k.h, k.w)
                                           : test::to_device(in, k.cin, k.d, k.h, k.w);
    auto dres = test::to_device_half(res, k.cout, od, oh, ow);
    auto dout = test::device_zeros_half(k.cout, od, oh, ow);
    deconv.validate(din.view, dout.view, k.residual ? &dres.view : nullptr, "deconv3d fp16 test");
    deconv.run(rt, din.view, dout.view, k.residual ? &dres.view : nullptr, "deconv3d fp16 test");
    const auto got = test::from_device(dout.view);
    const double ratio = test::half_output_ratio(got, want, kTol * (1 + test::compare(got, want).max_ref));
    INFO("worst |d| / tolerance " << ratio);
    CHECK(ratio <= 1.0);
  }
}

TEST_CASE("deconv3d writes a channel slice of a bigger buffer and leaves the rest alone", "[deconv3d][kernel]") {
  auto& rt = test::runtime();
  const int cin = 4, cout = 5, d = 2, h = 3, w = 4;
  auto wt = random_weights(cin, cout, 61);
  auto b = test::random_vector(cout, 62);
  ops::Deconv3d deconv(rt, {cin, cout, true}, wt, b);
  const int ovol = 8 * d * h * w;
  auto in = test::random_vector(std::size_t(cin) * d * h * w, 63);
  auto res = test::random_vector(std::size_t(cout) * ovol, 64);
  auto want = naive_deconv3d(in, cin, d, h, w, wt, b, cout, &res, true);

  auto din = test::to_device(in, cin, d, h, w);
  auto dout = test::to_device(std::vector<float>(std::size_t(9) * ovol, -7.25f), 9, 2 * d, 2 * h, 2 * w);
  TensorView out_v{&dout.buffer, 2 * ovol, cout, 2 * d, 2 * h, 2 * w};
  rt.write(dout.buffer, out_v.offset * sizeof(float), res.size() * sizeof(float), res.data());
  deconv.run(rt, din.view, out_v, &out_v, "deconv3d slice, in-place residual");
  auto got = test::from_device(dout.view);
  std::vector<float> slice(got.begin() + 2 * ovol, got.begin() + 7 * ovol);
  auto diff = test::compare(slice, want);
  CHECK(diff.max_abs <= kTol * (1 + diff.max_ref));
  bool untouched = true;
  for (int i = 0; i < 9 * ovol; ++i)
    if ((i < 2 * ovol || i >= 7 * ovol) && got[i] != -7.25f) untouched = false;
  CHECK(untouched);
}

TEST_CASE("deconv3d's stores past the caches give the same outputs bit for bit", "[deconv3d][kernel]") {
  // The non-temporal path (outputs larger than the last-level cache, forced here for small ones) on the
  // 16-voxel stores of the default x 8 tile: whole aligned lines (output W 32), a row ending in a partial
  // tile (W 38), and an output view 3 floats into its buffer (no line aligned: plain stores), in place.
  auto& rt = test::runtime();
  struct Case {
    int cin, cout, d, h, w, offset;
  };
  for (const Case& k : {Case{8, 32, 2, 3, 16, 0}, Case{5, 20, 2, 3, 19, 0}, Case{8, 16, 2, 2, 16, 3}}) {
    INFO("cin " << k.cin << " cout " << k.cout << " in " << k.d << "x" << k.h << "x" << k.w << " offset " << k.offset);
    auto w = random_weights(k.cin, k.cout, 71 + k.cin);
    auto b = test::random_vector(k.cout, 72);
    auto in = test::random_vector(std::size_t(k.cin) * k.d * k.h * k.w, 73);
    const int od = 2 * k.d, oh = 2 * k.h, ow = 2 * k.w;
    const std::size_t n_out = std::size_t(k.cout) * od * oh * ow;
    auto res = test::random_vector(n_out, 74);
    auto want = naive_deconv3d(in, k.cin, k.d, k.h, k.w, w, b, k.cout, &res, true);
    auto din = test::to_device(in, k.cin, k.d, k.h, k.w);
    std::vector<float> results[2];
    for (int stream = 0; stream < 2; ++stream) {
      ops::Deconv3d deconv(rt, {k.cin, k.cout, true}, w, b);
      if (stream) deconv.set_stream_stores({0});
      std::vector<float> buf(n_out + k.offset, -7.25f);
      std::copy(res.begin(), res.end(), buf.begin() + k.offset);
      auto dbuf = test::to_device(buf, 1, 1, 1, int(buf.size()));
      TensorView out_v{&dbuf.buffer, k.offset, k.cout, od, oh, ow};
      deconv.run(rt, din.view, out_v, &out_v, "deconv3d stream test");
      auto got = test::from_device(dbuf.view);
      CHECK(std::all_of(got.begin(), got.begin() + k.offset, [](float v) { return v == -7.25f; }));
      results[stream].assign(got.begin() + k.offset, got.end());
    }
    auto diff = test::compare(results[1], want);
    CHECK(diff.max_abs <= kTol * (1 + diff.max_ref));
    CHECK(results[1] == results[0]);
  }
}

TEST_CASE("deconv3d rejects bad shapes, weights and tiles with InvalidArgument", "[deconv3d]") {
  auto& rt = test::runtime();
  auto is_invalid = [](const Error& e) { return e.code() == ErrorCode::InvalidArgument; };
  const int cin = 4, cout = 3;
  auto w = random_weights(cin, cout, 71);
  auto b = test::random_vector(cout, 72);
  CHECK_THROWS_MATCHES(ops::Deconv3d(rt, {cin, 0, false}, w, b), Error, Catch::Predicate<Error>(is_invalid));
  CHECK_THROWS_MATCHES(ops::Deconv3d(rt, {cin, cout, false}, std::vector<float>(w.size() + 1), b), Error,
                       Catch::Predicate<Error>(is_invalid));
  CHECK_THROWS_MATCHES(ops::Deconv3d(rt, {cin, cout, false}, w, std::vector<float>(cout + 1)), Error,
                       Catch::Predicate<Error>(is_invalid));
  ops::Deconv3d deconv(rt, {cin, cout, false}, w, b);
  CHECK_THROWS_MATCHES(deconv.set_tiles(rt, {32, 1, 8}), Error, Catch::Predicate<Error>(is_invalid));
  CHECK_THROWS_MATCHES(deconv.set_tiles(rt, {16, 1, 17}), Error, Catch::Predicate<Error>(is_invalid));
  CHECK_THROWS_MATCHES(deconv.set_tiles(rt, {16, 0, 8}), Error, Catch::Predicate<Error>(is_invalid));
  CHECK(deconv.flops(2, 3, 4) == 2.0 * cin * cout * 27 * 24);

  auto in = test::device_zeros(cin, 2, 3, 4);
  auto out = test::device_zeros(cout, 4, 6, 8);
  CHECK_NOTHROW(deconv.validate(in.view, out.view, nullptr, "ok"));
  auto wrong_c = test::device_zeros(cin - 1, 2, 3, 4);
  CHECK_THROWS_WITH(deconv.validate(wrong_c.view, out.view, nullptr, "hg2.deconv1"),
                    Catch::Contains("hg2.deconv1") && Catch::Contains("3x2x3x4"));
  auto odd_out = test::device_zeros(cout, 4, 6, 7);  // output_padding 1 means exactly 2x
  CHECK_THROWS_WITH(deconv.validate(in.view, odd_out.view, nullptr, "d"),
                    Catch::Contains("3x4x6x7") && Catch::Contains("3x4x6x8"));
  CHECK_THROWS_MATCHES(deconv.validate(in.view, out.view, &odd_out.view, "d"), Error,
                       Catch::Predicate<Error>(is_invalid));
  TensorView small = out.view;
  small.offset = -1;
  CHECK_THROWS_MATCHES(deconv.validate(in.view, small, nullptr, "d"), Error, Catch::Predicate<Error>(is_invalid));
  rt.finish();
}

