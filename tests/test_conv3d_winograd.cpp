// Conv3dWinograd (F(4x4, 3x3) over H x W, direct sum over the depth taps) against a naive double-precision
// 3x3x3 convolution on random data: depth borders and depth ranges that do and do not divide D (each
// work-group's V ring wrapping, the slices a range transforms at its start), tile blocks that end in
// padding, H and W
// that are not multiples of the 4x4 tile or of the 64-pixel vector groups, odd channel counts, every GEMM
// register tile path, residual (also in place) and ReLU, NaN around the input and in the workspace (the
// masking and the zero border slices must never let it in), and bad input.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <utility>
#include <vector>

#include "ops/conv3d_winograd.hpp"
#include "psmnet/error.hpp"
#include "test_util.hpp"

using namespace psmnet;
using ops::Conv3dSpec;
using ops::Conv3dWinograd;
using ops::WinogradTiles;

namespace {

// As test_conv2d_winograd.cpp: F(4x4, 3x3)'s transforms make its float32 error ~10x a direct sum's; with
// weights scaled 1 / sqrt(27 cin) the worst case measured here is ~1e-5 * (1 + max|ref|) (see the INFO
// line); a wrong tap, slice or tile moves outputs by O(0.1).
constexpr double kRelTol = 1e-4;

// out = act(conv3x3x3(in, pad 1, stride 1) + bias [+ res]); weights [cout][cin][3][3][3].
std::vector<float> naive_conv3d(const std::vector<float>& in, int cin, int D, int H, int W, const std::vector<float>& w,
                                const std::vector<float>& b, int cout, const std::vector<float>* res, bool relu) {
  std::vector<float> out(std::size_t(cout) * D * H * W);
  for (int co = 0; co < cout; ++co)
    for (int z = 0; z < D; ++z)
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
          double s = b[co];
          for (int ci = 0; ci < cin; ++ci)
            for (int kz = 0; kz < 3; ++kz)
              for (int ky = 0; ky < 3; ++ky)
                for (int kx = 0; kx < 3; ++kx) {
                  const int iz = z - 1 + kz, iy = y - 1 + ky, ix = x - 1 + kx;
                  if (iz < 0 || iz >= D || iy < 0 || iy >= H || ix < 0 || ix >= W) continue;
                  s += double(in[((std::size_t(ci) * D + iz) * H + iy) * W + ix]) *
                       w[(std::size_t(co) * cin + ci) * 27 + kz * 9 + ky * 3 + kx];
                }
          const std::size_t o = ((std::size_t(co) * D + z) * H + y) * W + x;
          if (res) s += (*res)[o];
          if (relu) s = std::max(s, 0.0);
          out[o] = float(s);
        }
  return out;
}

struct Case {
  int cin, cout, d, h, w;
  bool relu, residual;
  int ranges = 0;  // depth ranges (0: by size)
  WinogradTiles tiles{};
  bool stream = false;  // every output store past the caches where it can (else the device's rule: none this small)
};

std::vector<float> check_case(const Case& c, std::uint32_t seed) {
  auto& rt = test::runtime();
  const Conv3dSpec s{c.cin, c.cout, 1, c.relu};
  const float ws = 1.f / std::sqrt(float(27 * c.cin));
  auto w = test::random_vector(std::size_t(c.cout) * c.cin * 27, seed, -ws, ws);
  auto b = test::random_vector(c.cout, seed + 1, -0.5f, 0.5f);
  auto x = test::random_vector(std::size_t(c.cin) * c.d * c.h * c.w, seed + 2);
  const std::size_t n_out = std::size_t(c.cout) * c.d * c.h * c.w;
  std::vector<float> r;
  if (c.residual) r = test::random_vector(n_out, seed + 3);
  Conv3dWinograd conv(rt, s, w, b, c.ranges, c.tiles);
  if (c.stream) conv.set_stream_stores({0});

  const int guard = 100;
  std::vector<float> in_buf(x.size() + 2 * guard, std::nanf(""));
  std::copy(x.begin(), x.end(), in_buf.begin() + guard);
  auto in = test::to_device(in_buf, 1, 1, 1, int(in_buf.size()));
  TensorView in_view{&in.buffer, guard, c.cin, c.d, c.h, c.w};
  auto out = test::to_device(std::vector<float>(n_out, std::nanf("")), c.cout, c.d, c.h, c.w);
  test::DeviceTensor res;
  if (c.residual) res = test::to_device(r, c.cout, c.d, c.h, c.w);
  const std::size_t n_ws = conv.workspace_floats(c.h, c.w);
  auto work = test::to_device(std::vector<float>(n_ws, std::nanf("")), int(n_ws), 1, 1, 1);
  conv.validate(in_view, out.view, c.residual ? &res.view : nullptr, work.view, "test");
  conv.run(rt, in_view, out.view, c.residual ? &res.view : nullptr, work.view, "test");
  std::vector<float> got = test::from_device(out.view);
  auto d = test::compare(got, naive_conv3d(x, c.cin, c.d, c.h, c.w, w, b, c.cout, c.residual ? &r : nullptr, c.relu));
  INFO(c.cin << "->" << c.cout << " at " << c.d << "x" << c.h << "x" << c.w << (c.relu ? " relu" : "")
             << (c.residual ? " +res" : "") << " depth ranges " << conv.depth_ranges(c.h, c.w) << " tile co" << c.tiles.co << " nt"
             << c.tiles.nt << " input lanes " << c.tiles.in_lanes << ": max err " << d.max_abs << " = "
             << d.max_abs / (1.0 + d.max_ref) << " x (1 + max|ref|), max |ref| " << d.max_ref);
  CHECK(d.max_abs <= kRelTol * (1.0 + d.max_ref));
  return got;
}

// fp16 storage: the input (and the output and residual) as half, V and M float. The reference is fed the
// same half-rounded input and residual; a half output may further move by its own rounding
// (test::half_output_ratio), a float one keeps the float32 tolerance.
void check_case_storage(const Case& c, std::uint32_t seed, Storage in_storage, Storage out_storage) {
  auto& rt = test::runtime();
  const Conv3dSpec s{c.cin, c.cout, 1, c.relu, in_storage, out_storage};
  const float ws = 1.f / std::sqrt(float(27 * c.cin));
  auto w = test::random_vector(std::size_t(c.cout) * c.cin * 27, seed, -ws, ws);
  auto b = test::random_vector(c.cout, seed + 1, -0.5f, 0.5f);
  auto x = test::random_vector(std::size_t(c.cin) * c.d * c.h * c.w, seed + 2);
  if (in_storage == Storage::Half) x = test::rounded_to_half(x);
  const std::size_t n_out = std::size_t(c.cout) * c.d * c.h * c.w;
  std::vector<float> r;
  if (c.residual) r = test::random_vector(n_out, seed + 3);
  if (c.residual && out_storage == Storage::Half) r = test::rounded_to_half(r);
  auto put = [](const std::vector<float>& v, Storage st, int ch, int d, int h, int wd) {
    return st == Storage::Half ? test::to_device_half(v, ch, d, h, wd) : test::to_device(v, ch, d, h, wd);
  };
  Conv3dWinograd conv(rt, s, w, b, c.ranges, c.tiles);
  auto in = put(x, in_storage, c.cin, c.d, c.h, c.w);
  auto out = put(std::vector<float>(n_out, std::nanf("")), out_storage, c.cout, c.d, c.h, c.w);
  test::DeviceTensor res;
  if (c.residual) res = put(r, out_storage, c.cout, c.d, c.h, c.w);
  const std::size_t n_ws = conv.workspace_floats(c.h, c.w);
  auto work = test::to_device(std::vector<float>(n_ws, std::nanf("")), int(n_ws), 1, 1, 1);
  conv.validate(in.view, out.view, c.residual ? &res.view : nullptr, work.view, "test fp16");
  conv.run(rt, in.view, out.view, c.residual ? &res.view : nullptr, work.view, "test fp16");
  const auto got = test::from_device(out.view);
  const auto want = naive_conv3d(x, c.cin, c.d, c.h, c.w, w, b, c.cout, c.residual ? &r : nullptr, c.relu);
  const test::Diff d = test::compare(got, want);
  const double fp32_tol = kRelTol * (1.0 + d.max_ref);
  INFO(c.cin << "->" << c.cout << " at " << c.d << "x" << c.h << "x" << c.w << " in "
             << (in_storage == Storage::Half ? "half" : "float") << ", out " << (out_storage == Storage::Half ? "half" : "float")
             << ": max err " << d.max_abs << ", max |ref| " << d.max_ref);
  if (out_storage == Storage::Half)
    CHECK(test::half_output_ratio(got, want, fp32_tol) <= 1.0);
  else
    CHECK(d.max_abs <= fp32_tol);
}

}  // namespace

TEST_CASE("conv3d_winograd with fp16 storage: half and mixed tensors match the naive conv on half-rounded inputs",
          "[conv3d_winograd][kernel][fp16]") {
  check_case_storage({32, 32, 5, 9, 70, true, true, 2}, 61, Storage::Half, Storage::Half);   // dres1.2-like
  check_case_storage({64, 64, 3, 6, 20, true, true}, 62, Storage::Float, Storage::Half);     // hourglass conv2
  check_case_storage({64, 64, 4, 5, 17, true, false}, 63, Storage::Float, Storage::Float);   // conv4: fp32 program
  check_case_storage({13, 9, 3, 4, 7, false, true}, 64, Storage::Half, Storage::Float);
}

TEST_CASE("conv3d_winograd refuses views stored otherwise than its spec says", "[conv3d_winograd][fp16]") {
  auto& rt = test::runtime();
  const Conv3dSpec s{32, 32, 1, true, Storage::Half, Storage::Half};
  Conv3dWinograd conv(rt, s, test::random_vector(32 * 32 * 27, 70), test::random_vector(32, 71));
  auto in_f = test::device_zeros(32, 2, 4, 8);
  auto in_h = test::device_zeros_half(32, 2, 4, 8);
  auto out_f = test::device_zeros(32, 2, 4, 8);
  auto out_h = test::device_zeros_half(32, 2, 4, 8);
  const std::size_t n_ws = conv.workspace_floats(4, 8);
  auto work = test::device_zeros(int(n_ws), 1, 1, 1);
  auto work_h = test::device_zeros_half(int(n_ws), 1, 1, 1);
  CHECK_NOTHROW(conv.validate(in_h.view, out_h.view, nullptr, work.view, "ok"));
  test::expect_invalid([&] { conv.validate(in_f.view, out_h.view, nullptr, work.view, "bad"); },
                       "input is stored as float, expected half");
  test::expect_invalid([&] { conv.validate(in_h.view, out_f.view, nullptr, work.view, "bad"); },
                       "output is stored as float, expected half");
  test::expect_invalid([&] { conv.validate(in_h.view, out_h.view, nullptr, work_h.view, "bad"); },
                       "workspace is stored as half, expected float");
}

TEST_CASE("conv3d_winograd: supports only stride-1 convs", "[conv3d_winograd]") {
  CHECK(Conv3dWinograd::supports({32, 32, 1, true}));
  CHECK_FALSE(Conv3dWinograd::supports({32, 64, 2, true}));
  CHECK_FALSE(Conv3dWinograd::considered({32, 64, 2, true}));
  CHECK_FALSE(Conv3dWinograd::considered({32, 1, 1, false}));  // the heads' last conv
}

TEST_CASE("conv3d_winograd is preferred where its workspace fits the budget", "[conv3d_winograd]") {
  const ops::Conv3dSpec c32{32, 32, 1, true}, c64{64, 64, 1, true};
  CHECK(Conv3dWinograd::preferred(c32, 64, 128));         // 256x512: dres0.2, dres1, classif*.0
  CHECK(Conv3dWinograd::preferred(c64, 32, 64));          // 256x512: conv2
  CHECK(Conv3dWinograd::preferred(c32, 64, 76));          // 300x250
  CHECK(Conv3dWinograd::preferred(c32, 96, 312));         // 384x1248: ~27 MB
  CHECK_FALSE(Conv3dWinograd::preferred(c32, 200, 600));  // 800x2400: ~114 MB, not measured
  CHECK(Conv3dWinograd::preferred(c64, 48, 156));         // 384x1248: conv2
  CHECK(Conv3dWinograd::preferred(c64, 24, 78));          // 384x1248: conv4
  CHECK_FALSE(Conv3dWinograd::preferred({32, 1, 1, false}, 64, 128));
  CHECK_FALSE(Conv3dWinograd::preferred({32, 64, 2, true}, 64, 128));
}

TEST_CASE("conv3d_winograd splits the depth where there are few tile blocks, and its workspace is 3 V slices per range",
          "[conv3d_winograd]") {
  const Conv3dSpec c32{32, 32, 1, true}, c64{64, 64, 1, true};
  // 2 work-groups per compute unit: on 2 units, 256x512's 16 blocks of 2 vectors, 4 and 2 blocks.
  CHECK(Conv3dWinograd::default_depth_ranges(c32, 2, 64, 128, 2) == 1);
  CHECK(Conv3dWinograd::default_depth_ranges(c64, 2, 32, 64, 2) == 1);
  CHECK(Conv3dWinograd::default_depth_ranges(c64, 2, 16, 32, 2) == 2);
  CHECK(Conv3dWinograd::default_depth_ranges(c64, 2, 16, 32, 0) == 1);   // unknown: as 1 unit
  CHECK(Conv3dWinograd::default_depth_ranges(c64, 2, 16, 32, 8) == 8);    // 16 groups for 8 units
  // 64 groups for 32 units would be 16 ranges of 4 blocks, 57 MB: 14 (48 MB) fit the budget.
  CHECK(Conv3dWinograd::default_depth_ranges(c64, 2, 32, 64, 32) == 14);
  CHECK(Conv3dWinograd::default_depth_ranges(c32, 1, 1, 1, 1000) == 64);  // at most 64
  // Never past the budget by ranges: 384x1248's 32-channel layers (~27 MB a range) on 64 units keep one.
  CHECK(Conv3dWinograd::default_depth_ranges(c32, 2, 96, 312, 64) == 1);
  CHECK(Conv3dWinograd::workspace_floats(c32, 96, 312, 64) * sizeof(float) <= Conv3dWinograd::kWorkspaceBudget);
  // One range: three slices of V (36 positions x 32 channels x the tiles, padded), within the budget.
  const std::size_t three_slices = std::size_t(3) * 36 * 32 * 24 * 78;
  CHECK(Conv3dWinograd::workspace_floats(c32, 96, 312, 2) >= three_slices);
  CHECK(Conv3dWinograd::workspace_floats(c32, 96, 312, 2) <= three_slices * 5 / 4);
  // Each range its own ring: 4 ranges take 4x one range's.
  auto& rt = test::runtime();
  const auto w = test::random_vector(64 * 64 * 27, 80), b = test::random_vector(64, 81);
  CHECK(Conv3dWinograd(rt, c64, w, b, 4).workspace_floats(16, 32) == 4 * Conv3dWinograd(rt, c64, w, b, 1).workspace_floats(16, 32));
}

TEST_CASE("conv3d_winograd matches the naive 3D conv at the depth borders and depth range edges", "[conv3d_winograd][kernel]") {
  std::uint32_t seed = 100;
  // D = 1 (both borders in one slice), D = 2 with more ranges than slices, and ranges that divide D or
  // leave a short last one (5 in 2: 3 + 2; 7 in 3: 3 + 3 + 1), one slice each (5 in 5), by size (0).
  for (const Case& c : {Case{4, 8, 1, 6, 9, true, false, 1}, Case{4, 8, 2, 6, 9, false, true, 4},
                        Case{8, 8, 5, 7, 13, true, true, 2}, Case{8, 8, 5, 7, 13, true, false, 5},
                        Case{8, 16, 7, 4, 4, false, true, 3}, Case{5, 3, 6, 5, 11, true, true, 0}})
    check_case(c, seed += 10);
}

TEST_CASE("conv3d_winograd matches the naive 3D conv on awkward sizes and PSMNet's channel counts", "[conv3d_winograd][kernel]") {
  std::uint32_t seed = 200;
  // W past one 64-pixel group (70, 130), odd H, single pixels, 32 and 64 channels as in PSMNet.
  for (const Case& c : {Case{32, 32, 4, 9, 70, true, false}, Case{64, 64, 3, 5, 130, true, true},
                        Case{32, 32, 3, 1, 1, true, true}, Case{1, 1, 3, 3, 3, false, false},
                        Case{3, 33, 3, 13, 17, false, true}})
    check_case(c, seed += 10);
}

TEST_CASE("conv3d_winograd is correct for every GEMM register tile", "[conv3d_winograd][kernel]") {
  std::uint32_t seed = 300;
  // {32, 4}: the largest tile, whose private block of 36 x 32 x 4 vectors (295 KB) lives on the stack.
  for (WinogradTiles t : {WinogradTiles{1, 1}, WinogradTiles{4, 2}, WinogradTiles{8, 4}, WinogradTiles{16, 1},
                          WinogradTiles{32, 4}})
    check_case({16, 24, 3, 9, 70, true, true, 2, t}, seed += 10);
}

TEST_CASE("conv3d_winograd: the 8- and 16-lane input transforms match the naive conv and each other bit for bit",
          "[conv3d_winograd][kernel][oclgrind]") {
  // The same arithmetic per element in either width (kernels/conv2d_winograd.cl): a slice narrower than
  // one 8-tile half (W 9), one ending inside the second half of a group (W 70), and the depth borders.
  std::uint32_t seed = 350;
  for (Case c : {Case{8, 12, 3, 9, 20, true, true, 2}, Case{5, 9, 4, 7, 70, false, true, 0},
                 Case{3, 8, 2, 5, 9, true, false, 1}}) {
    c.tiles.in_lanes = 8;
    const std::vector<float> eight = check_case(c, seed += 10);
    c.tiles.in_lanes = 16;
    CHECK(check_case(c, seed) == eight);
  }
}

TEST_CASE("conv3d_winograd's stores past the caches give the same outputs bit for bit", "[conv3d_winograd][kernel]") {
  // The non-temporal path (an output larger than the last-level cache, forced here for small ones): W 64
  // and 128 (every 16-pixel store a whole aligned line), W 70 (the partial groups take plain stores), a
  // residual, and fp32 only (half outputs never stream).
  std::uint32_t seed = 380;
  for (Case c : {Case{8, 16, 3, 8, 64, true, true, 2}, Case{32, 32, 2, 4, 128, true, false, 0},
                 Case{5, 9, 4, 7, 70, false, true, 0}}) {
    const std::vector<float> plain = check_case(c, seed += 10);
    c.stream = true;
    CHECK(check_case(c, seed) == plain);
  }
}

TEST_CASE("conv3d_winograd under the checker: one small case with a partial tile block", "[conv3d_winograd][kernel][oclgrind]") {
  // 3 tile rows x 1 vector of 16 tiles against blocks of 2 (the default nt): the second block reads padding.
  check_case({8, 12, 3, 9, 20, true, true, 2}, 400);
}

TEST_CASE("conv3d_winograd adds the residual in place when it is the output itself", "[conv3d_winograd][kernel]") {
  auto& rt = test::runtime();
  const int cin = 8, cout = 16, D = 5, H = 6, W = 10;
  const Conv3dSpec s{cin, cout, 1, true};
  auto w = test::random_vector(std::size_t(cout) * cin * 27, 21, -0.1f, 0.1f);
  auto b = test::random_vector(cout, 22);
  auto x = test::random_vector(std::size_t(cin) * D * H * W, 23);
  auto r = test::random_vector(std::size_t(cout) * D * H * W, 24);
  Conv3dWinograd conv(rt, s, w, b, 2);
  auto in = test::to_device(x, cin, D, H, W);
  auto out = test::to_device(r, cout, D, H, W);
  const std::size_t n_ws = conv.workspace_floats(H, W);
  auto work = test::device_zeros(int(n_ws), 1, 1, 1);
  conv.validate(in.view, out.view, &out.view, work.view, "in-place");
  conv.run(rt, in.view, out.view, &out.view, work.view, "in-place");
  auto d = test::compare(test::from_device(out.view), naive_conv3d(x, cin, D, H, W, w, b, cout, &r, true));
  INFO("max err " << d.max_abs << ", max |ref| " << d.max_ref);
  CHECK(d.max_abs <= kRelTol * (1.0 + d.max_ref));
}

TEST_CASE("conv3d_winograd rejects bad specs, shapes and workspaces with InvalidArgument", "[conv3d_winograd]") {
  auto& rt = test::runtime();
  const Conv3dSpec s{4, 6, 1, false};
  std::vector<float> w(6 * 4 * 27), b(6);
  test::expect_invalid([&] { Conv3dWinograd(rt, s, std::vector<float>(10), b); }, "weights");
  test::expect_invalid([&] { Conv3dWinograd(rt, s, w, std::vector<float>(5)); }, "biases");
  test::expect_invalid([&] { Conv3dWinograd(rt, {4, 6, 2, false}, w, b); }, "stride 1");
  test::expect_invalid([&] { Conv3dWinograd(rt, s, w, b, 65); }, "depth ranges");
  test::expect_invalid([&] { Conv3dWinograd(rt, s, w, b, 0, WinogradTiles{64, 1}); }, "GEMM tile");

  Conv3dWinograd conv(rt, s, w, b);
  auto in = test::device_zeros(4, 3, 5, 7);
  auto out = test::device_zeros(6, 3, 5, 7);
  const int ws = int(conv.workspace_floats(5, 7));
  auto work = test::device_zeros(ws, 1, 1, 1);
  CHECK_NOTHROW(conv.validate(in.view, out.view, nullptr, work.view, "ok"));
  conv.run(rt, in.view, out.view, nullptr, work.view, "ok");
  auto wrong_cin = test::device_zeros(3, 3, 5, 7);
  test::expect_invalid([&] { conv.validate(wrong_cin.view, out.view, nullptr, work.view, "layer_x"); }, "layer_x");
  auto wrong_d = test::device_zeros(6, 2, 5, 7);
  test::expect_invalid([&] { conv.validate(in.view, wrong_d.view, nullptr, work.view, "layer_y"); }, "output");
  test::expect_invalid([&] { conv.validate(in.view, out.view, &wrong_d.view, work.view, "res"); }, "residual");
  auto small = test::device_zeros(ws - 1, 1, 1, 1);
  test::expect_invalid([&] { conv.validate(in.view, out.view, nullptr, small.view, "ws"); }, "workspace has");
  auto both = test::device_zeros(640 + ws, 1, 1, 1);
  TensorView out_part{&both.buffer, 0, 6, 3, 5, 7}, ws_part{&both.buffer, 624, ws, 1, 1, 1};
  test::expect_invalid([&] { conv.validate(in.view, out_part, nullptr, ws_part, "ovl"); }, "overlaps");
  TensorView ws_odd{&both.buffer, 636, ws, 1, 1, 1};
  test::expect_invalid([&] { conv.validate(in.view, out_part, nullptr, ws_odd, "odd"); }, "multiple of 16");
  TensorView ws_after{&both.buffer, 640, ws, 1, 1, 1};
  CHECK_NOTHROW(conv.validate(in.view, out_part, nullptr, ws_after, "disjoint"));
  rt.finish();
}

// Not run by default (hidden tag): the Winograd variant against the direct Conv3d at PSMNet's 256x512
// D=192 stride-1 shapes, printing each layer's error (the kernel tests above bound it at small sizes).
// ./build/tests/psmnet_tests "[conv3d_winograd_error]" -s
TEST_CASE("conv3d_winograd vs direct conv3d error at PSMNet shapes", "[.][conv3d_winograd_error]") {
  auto& rt = test::runtime();
  struct Shape {
    const char* layers;
    int c, d, h, w;
  };
  for (const Shape& sh : {Shape{"dres0.2, dres1, classif*.0", 32, 48, 64, 128}, Shape{"hourglass conv2", 64, 24, 32, 64},
                          Shape{"hourglass conv4", 64, 12, 16, 32}}) {
    const Conv3dSpec s{sh.c, sh.c, 1, true};
    const float ws = 1.f / std::sqrt(float(27 * sh.c));
    auto w = test::random_vector(std::size_t(sh.c) * sh.c * 27, 7, -ws, ws);
    auto b = test::random_vector(sh.c, 8, -0.5f, 0.5f);
    auto in = test::to_device(test::random_vector(std::size_t(sh.c) * sh.d * sh.h * sh.w, 9), sh.c, sh.d, sh.h, sh.w);
    auto res = test::to_device(test::random_vector(std::size_t(sh.c) * sh.d * sh.h * sh.w, 10), sh.c, sh.d, sh.h, sh.w);
    auto out_w = test::device_zeros(sh.c, sh.d, sh.h, sh.w), out_d = test::device_zeros(sh.c, sh.d, sh.h, sh.w);
    Conv3dWinograd wino(rt, s, w, b);
    ops::Conv3d direct(rt, s, w, b);
    const std::size_t n_ws = wino.workspace_floats(sh.h, sh.w);
    auto work = test::device_zeros(int(n_ws), 1, 1, 1);
    wino.run(rt, in.view, out_w.view, &res.view, work.view, "winograd");
    direct.run(rt, in.view, out_d.view, &res.view, "direct");
    auto d = test::compare(test::from_device(out_w.view), test::from_device(out_d.view));
    std::printf("  %dx%d at %dx%dx%d (%s): max |d| %.3g, mean |d| %.3g, max |ref| %.3g\n", sh.c, sh.c, sh.d, sh.h,
                sh.w, sh.layers, d.max_abs, d.mean_abs, d.max_ref);
    CHECK(d.max_abs <= kRelTol * (1.0 + d.max_ref));
  }
}
