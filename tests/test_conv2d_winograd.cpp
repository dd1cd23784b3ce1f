// Conv2dWinograd (F(4x4, 3x3)) against a naive double-precision direct convolution on random data:
// PSMNet's 3x3 stride-1 shapes (dilation 1 and 2), sizes that are not multiples of the 4x4 tile or of the
// 16-tile vector groups, odd channel counts, every GEMM register tile path, residual / ReLU / slice /
// in-place outputs, NaN around the input (the border masking must never let it in), and bad input.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>
#include <tuple>

#include "ops/conv2d.hpp"
#include "ops/conv2d_winograd.hpp"
#include "psmnet/error.hpp"
#include "naive_conv2d.hpp"
#include "test_util.hpp"

using namespace psmnet;
using ops::Conv2dSpec;
using ops::Conv2dWinograd;
using ops::WinogradTiles;

namespace {

using test::naive_conv2d;

// Tolerance. F(4x4, 3x3) computes each output from 36 transformed products whose transforms have
// coefficients up to 5 (B^T), 8 (A^T) and 1/4..1/24 (G): the float32 rounding of the transformed values
// is ~10x that of a direct sum (Lavin & Gray; Barabasz et al. 2020 measure F(4,3) float32 errors
// ~10-20x direct). For uniform [-1, 1] data the worst case measured here is 1.3e-5 * (1 + max|ref|)
// (320 -> 128; see the INFO line); 1e-4 * (1 + max|ref|) leaves margin while one wrong coefficient or a misplaced
// tile (errors of O(0.1..1) on many outputs) exceeds it by orders of magnitude.
constexpr double kRelTol = 1e-4;

Conv2dSpec spec(int cin, int cout, int dil, int pad, bool relu) {
  Conv2dSpec s;
  s.cin = cin, s.cout = cout, s.kernel = 3, s.stride = 1, s.dilation = dil, s.pad = pad, s.relu = relu;
  return s;
}

struct Case {
  Conv2dSpec spec;
  int h = 1, w = 1;
  bool residual = false;
  WinogradTiles tiles{};
  std::size_t workspace_budget = Conv2dWinograd::kWorkspaceBudget;  // less: chunks of tile rows
  ops::WinogradTransforms transforms = ops::WinogradTransforms::Vectors;
};

std::string describe(const Case& c) {
  const auto& s = c.spec;
  return std::to_string(s.cin) + "->" + std::to_string(s.cout) + " d" + std::to_string(s.dilation) + " p" +
         std::to_string(s.pad) + (s.relu ? " relu" : "") + (c.residual ? " +res" : "") + " at " +
         std::to_string(c.h) + "x" + std::to_string(c.w) + " tile co" + std::to_string(c.tiles.co) + " nt" +
         std::to_string(c.tiles.nt) + " wg " + std::to_string(c.tiles.wg_x) + "x" + std::to_string(c.tiles.wg_y) +
         " input lanes " + std::to_string(c.tiles.in_lanes) +
         (c.transforms == ops::WinogradTransforms::Pixels ? " pixel transforms" : "");
}

// Runs one case with the input inside a bigger buffer surrounded by NaN, compares, and returns the output.
std::vector<float> check_case(const Case& c, std::uint32_t seed) {
  auto& rt = test::runtime();
  const Conv2dSpec& s = c.spec;
  auto w = test::random_vector(std::size_t(s.cout) * s.cin * 9, seed);
  auto b = test::random_vector(s.cout, seed + 1, -0.5f, 0.5f);
  auto x = test::random_vector(std::size_t(s.cin) * c.h * c.w, seed + 2);
  Conv2dWinograd conv(rt, s, w, b, c.tiles, c.workspace_budget, c.transforms);
  const int ho = conv.out_size(c.h), wo = conv.out_size(c.w);
  REQUIRE(ho >= 1);
  REQUIRE(wo >= 1);
  std::vector<float> r;
  if (c.residual) r = test::random_vector(std::size_t(s.cout) * ho * wo, seed + 3);

  const int guard = 100;
  std::vector<float> in_buf(x.size() + 2 * guard, std::nanf(""));
  std::copy(x.begin(), x.end(), in_buf.begin() + guard);
  auto in = test::to_device(in_buf, 1, 1, 1, int(in_buf.size()));
  TensorView in_view{&in.buffer, guard, s.cin, 1, c.h, c.w};
  auto out = test::to_device(std::vector<float>(std::size_t(s.cout) * ho * wo, std::nanf("")), s.cout, 1, ho, wo);
  test::DeviceTensor res;
  if (c.residual) res = test::to_device(r, s.cout, 1, ho, wo);
  // NaN-filled workspace: every value the kernels read must have been written first.
  const std::size_t ws = conv.workspace_floats(ho, wo);
  auto work = test::to_device(std::vector<float>(ws, std::nanf("")), int(ws), 1, 1, 1);
  conv.run(rt, in_view, out.view, c.residual ? &res.view : nullptr, work.view, "test");
  auto got = test::from_device(out.view);
  auto want = naive_conv2d(s, x, c.h, c.w, w, b, c.residual ? &r : nullptr, ho, wo);
  auto d = test::compare(got, want);
  INFO(describe(c) << ": max err " << d.max_abs << " = " << d.max_abs / (1.0 + d.max_ref)
                   << " x (1 + max|ref|), mean err " << d.mean_abs << ", max |ref| " << d.max_ref);
  CHECK(d.max_abs <= kRelTol * (1.0 + d.max_ref));
  return got;
}

}  // namespace

TEST_CASE("conv2d_winograd: supports only 3x3 stride-1 convs with dilation 1 or 2", "[conv2d_winograd]") {
  CHECK(Conv2dWinograd::supports(spec(32, 32, 1, 1, true)));
  CHECK(Conv2dWinograd::supports(spec(128, 128, 2, 2, false)));
  Conv2dSpec s = spec(32, 32, 1, 1, true);
  s.stride = 2;
  CHECK_FALSE(Conv2dWinograd::supports(s));
  s = spec(32, 32, 1, 0, true);
  s.kernel = 1;
  CHECK_FALSE(Conv2dWinograd::supports(s));
  CHECK_FALSE(Conv2dWinograd::supports(spec(32, 32, 3, 3, true)));
  auto& rt = test::runtime();
  Conv2dWinograd c(rt, spec(4, 6, 2, 2, false), std::vector<float>(6 * 4 * 9), std::vector<float>(6));
  CHECK(c.out_size(7) == 7);
  CHECK(c.flops(7, 9) == 2.0 * 4 * 9 * 6 * 63);
  // V (36 x cin x tiles) and M (36 x padded cout x tiles): 2 tile rows of 16 padded tiles = 32 tiles,
  // rows padded to 48 floats and planes to 4 * 48 + 16 (V) and 8 * 48 + 16 (M): odd numbers of lines.
  CHECK(c.workspace_floats(7, 9) == 36u * (4 * 48 + 16) + 36u * (8 * 48 + 16));
  CHECK(Conv2dWinograd::workspace_floats(spec(4, 6, 2, 2, false), 7, 9) == c.workspace_floats(7, 9));
}

TEST_CASE("conv2d_winograd matches the reference on every PSMNet shape", "[conv2d_winograd][kernel]") {
  // PSMNet's channel counts and dilations on shrunk, odd maps; widths up to 211 so that row groups of 64
  // pixels take the interior path as well as the left/right border paths.
  const Case cases[] = {
      {spec(32, 32, 1, 1, true), 17, 31},            // firstconv 2/3, layer1 conv1
      {spec(32, 32, 1, 1, false), 13, 150, true},    // layer1 conv2 + identity residual
      {spec(64, 64, 1, 1, true), 9, 29},             // layer2 conv1
      {spec(64, 64, 1, 1, false), 11, 211, true},    // layer2 conv2 + residual
      {spec(64, 128, 1, 1, true), 9, 29},            // layer3 first conv
      {spec(128, 128, 1, 1, false), 9, 70, true},    // layer3 conv2 + residual
      {spec(128, 128, 2, 2, true), 9, 37},           // layer4 dilation 2
      {spec(128, 128, 2, 2, false), 10, 150, true},  // layer4 conv2 + residual
      {spec(320, 128, 1, 1, true), 6, 27},           // lastconv 3x3 on the concatenation
  };
  std::uint32_t seed = 300;
  for (const auto& c : cases) check_case(c, seed += 10);
}

TEST_CASE("conv2d_winograd matches the reference on awkward sizes", "[conv2d_winograd][kernel]") {
  const int dil = GENERATE(1, 2);
  const int pad = GENERATE(0, 1, 2);
  // Channel counts that are not multiples of the GEMM tile (8) or of the work-group (8).
  const auto cio = GENERATE(std::make_pair(3, 13), std::make_pair(13, 7), std::make_pair(32, 33));
  // Maps smaller than one tile, not multiples of 4 (or 8 for dilation 2), wider than one 64-pixel group.
  const auto hw = GENERATE(std::make_pair(5, 5), std::make_pair(7, 11), std::make_pair(6, 70), std::make_pair(17, 29),
                           std::make_pair(9, 133));
  const bool residual = GENERATE(false, true);
  if (hw.first + 2 * pad - 2 * dil < 1 || hw.second + 2 * pad - 2 * dil < 1) return;
  Case c{spec(cio.first, cio.second, dil, pad, !residual), hw.first, hw.second, residual};
  check_case(c, 7u + std::uint32_t(cio.second * 131 + hw.second * 7 + hw.first + pad * 1000 + dil * 5000));
  // ReLU together with the residual (ReLU after the add) on one map size.
  if (residual && hw.first == 7) {
    c.spec.relu = true;
    check_case(c, 99u);
  }
}

TEST_CASE("conv2d_winograd: single pixels and single channels", "[conv2d_winograd][kernel]") {
  check_case({spec(1, 1, 1, 1, false), 1, 1}, 1);
  check_case({spec(1, 1, 2, 2, true), 1, 1, true}, 2);
  check_case({spec(5, 1, 1, 1, true), 3, 2}, 3);
  check_case({spec(1, 9, 2, 2, false), 2, 9, true}, 4);
}

TEST_CASE("conv2d_winograd is correct for every GEMM register tile", "[conv2d_winograd][kernel][oclgrind]") {
  // nt 3: the tile count (a multiple of 16) is not always a multiple of 48, so the partial last block runs.
  const WinogradTiles t = GENERATE(values<WinogradTiles>({{1, 1}, {4, 3}, {8, 1}, {8, 3}, {16, 2}, {32, 1}}));
  check_case({spec(9, 33, 1, 1, true), 13, 37, true, t}, 11);
  check_case({spec(6, 13, 2, 2, false), 9, 23, false, t}, 12);
}

TEST_CASE("conv2d_winograd with its transforms per tile (the GPU form) matches the reference and the vector form",
          "[conv2d_winograd][kernel][oclgrind]") {
  // Dilation 1 and 2 (the lattice of interleaved tiles), a row of tiles shorter than a work-group and one
  // longer (75 columns: 2 groups of 16 tiles for dilation 1), a residual, and chunks of tile rows.
  const auto px = ops::WinogradTransforms::Pixels;
  for (const auto& [s, h, w, residual] : {std::tuple{spec(9, 33, 1, 1, true), 13, 37, true},
                                         std::tuple{spec(6, 13, 2, 2, false), 9, 75, false},
                                         std::tuple{spec(16, 8, 1, 1, true), 5, 3, true}}) {
    Case c{s, h, w, residual};
    const std::vector<float> vectors = check_case(c, 21);
    c.transforms = px;
    const std::vector<float> pixels = check_case(c, 21);
    // The same sums in the same order per element: the two forms agree to the last bit.
    CHECK(pixels == vectors);
    c.workspace_budget = 1;  // the smallest chunks: one lattice row of tiles at a time
    CHECK(check_case(c, 21) == vectors);
  }
}

TEST_CASE("conv2d_winograd: the 8- and 16-lane input transforms match the reference and each other bit for bit",
          "[conv2d_winograd][kernel]") {
  // The 8-lane form (CPUs with 8-float registers) does each element's arithmetic as the 16-lane one, so the
  // outputs agree to the last bit. Both dilations and pads, maps narrower than one 8-tile half, ending in
  // either half of a 64-pixel group, past two groups, with NaN around the input (check_case), and chunks of
  // tile rows (the halo rows read from the chunk above).
  const int dil = GENERATE(1, 2);
  const int pad = GENERATE(0, 1, 2);
  for (const auto& [h, w] : {std::pair{7, 5}, std::pair{9, 29}, std::pair{13, 45}, std::pair{6, 133}}) {
    if (h + 2 * pad - 2 * dil < 1 || w + 2 * pad - 2 * dil < 1) continue;
    for (std::size_t budget : {Conv2dWinograd::kWorkspaceBudget, std::size_t(1)}) {
      Case c{spec(5, 11, dil, pad, true), h, w, true, {}, budget};
      c.tiles.in_lanes = 8;
      const std::vector<float> eight = check_case(c, 31u + std::uint32_t(w * 7 + pad * 100 + dil * 1000));
      c.tiles.in_lanes = 16;
      CHECK(check_case(c, 31u + std::uint32_t(w * 7 + pad * 100 + dil * 1000)) == eight);
    }
  }
}

TEST_CASE("conv2d_winograd under the checker: the 8- and 16-lane input transforms, both dilations",
          "[conv2d_winograd][kernel][oclgrind]") {
  for (const auto& [dil, w] : {std::pair{1, 45}, std::pair{2, 29}}) {
    Case c{spec(3, 8, dil, dil, true), 9, w, true};
    c.tiles.in_lanes = 8;
    const std::vector<float> eight = check_case(c, 61u + std::uint32_t(dil));
    c.tiles.in_lanes = 16;
    CHECK(check_case(c, 61u + std::uint32_t(dil)) == eight);
  }
}

TEST_CASE("conv2d_winograd in chunks of tile rows: the one-pass output bit for bit, in a smaller workspace",
          "[conv2d_winograd][kernel][oclgrind]") {
  // A budget below one lattice row of tiles (1 row, 2 for dilation 2) gives the smallest chunks; a third
  // of the one-pass workspace gives chunks of several rows with a shorter last one. The chunks' borders
  // fall inside the map, where the input transform reads rows of the chunk above (its halo).
  const int dil = GENERATE(1, 2);
  const bool residual = GENERATE(false, true);
  auto& rt = test::runtime();
  const Conv2dSpec s = spec(6, 11, dil, dil, !residual);
  const int h = 37, w = 21;
  Conv2dWinograd whole(rt, s, std::vector<float>(11 * 6 * 9), std::vector<float>(11));
  const std::size_t one_pass = whole.workspace_floats(h, w) * sizeof(float);
  for (std::size_t budget : {std::size_t(1), one_pass / 3}) {
    INFO("dilation " << dil << ", budget " << budget << " of " << one_pass << " bytes");
    Conv2dWinograd chunked(rt, s, std::vector<float>(11 * 6 * 9), std::vector<float>(11), {}, budget);
    CHECK(chunked.workspace_floats(h, w) * sizeof(float) < one_pass);
    if (budget > 1) CHECK(chunked.workspace_floats(h, w) * sizeof(float) <= budget);
    const std::vector<float> a = check_case({s, h, w, residual}, 41);
    const std::vector<float> b = check_case({s, h, w, residual, {}, budget}, 41);
    REQUIRE(a.size() == b.size());
    CHECK(std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0);
  }
}

TEST_CASE("conv2d_winograd is correct for every GEMM work-group shape", "[conv2d_winograd][kernel]") {
  // wg_y work-items loop over the co blocks wg_y apart: more of them than co blocks (5 here), a count that
  // does not divide them, one, and the default.
  const WinogradTiles t = GENERATE(values<WinogradTiles>({{8, 3, 8, 16}, {8, 3, 2, 2}, {8, 3, 16, 1}, {8, 3, 1, 0}}));
  check_case({spec(7, 37, 1, 1, true), 11, 29, true, t}, 13);
  check_case({spec(5, 40, 2, 2, false), 10, 19, false, t}, 14);
}

TEST_CASE("conv2d_winograd writes into a channel slice of a bigger tensor and nowhere else", "[conv2d_winograd][kernel]") {
  auto& rt = test::runtime();
  const Conv2dSpec s = spec(32, 13, 1, 1, true);
  const int H = 7, W = 75, total_c = 40, c0 = 17;  // channels 17..29 of a 40-channel tensor
  auto w = test::random_vector(std::size_t(13) * 32 * 9, 1);
  auto b = test::random_vector(13, 2);
  auto x = test::random_vector(std::size_t(32) * H * W, 3);
  auto r = test::random_vector(std::size_t(13) * H * W, 4);
  Conv2dWinograd conv(rt, s, w, b);
  auto in = test::to_device(x, 32, 1, H, W);
  std::vector<float> res_buf(5 + r.size(), 0.f);
  std::copy(r.begin(), r.end(), res_buf.begin() + 5);
  auto res = test::to_device(res_buf, 1, 1, 1, int(res_buf.size()));
  TensorView res_view{&res.buffer, 5, 13, 1, H, W};
  const test::SentinelSlice out(total_c, c0, 13, H, W);
  // The workspace sits at an offset inside a buffer of its own.
  const std::size_t ws = conv.workspace_floats(H, W);
  auto work = test::device_zeros(1, 1, 1, int(ws + 32));
  TensorView ws_view{&work.buffer, 32, int(ws), 1, 1, 1};
  conv.run(rt, in.view, out.view, &res_view, ws_view, "slice");
  auto d = test::compare(out.slice(), naive_conv2d(s, x, H, W, w, b, &r, H, W));
  INFO("max err " << d.max_abs << ", max |ref| " << d.max_ref);
  CHECK(d.max_abs <= kRelTol * (1.0 + d.max_ref));
  CHECK(out.touched_outside() == 0);
}

TEST_CASE("conv2d_winograd adds the residual in place when it is the output itself", "[conv2d_winograd][kernel]") {
  auto& rt = test::runtime();
  const Conv2dSpec s = spec(8, 33, 2, 2, true);
  const int H = 11, W = 19;
  auto w = test::random_vector(std::size_t(33) * 8 * 9, 21);
  auto b = test::random_vector(33, 22);
  auto x = test::random_vector(std::size_t(8) * H * W, 23);
  auto r = test::random_vector(std::size_t(33) * H * W, 24);
  Conv2dWinograd conv(rt, s, w, b);
  auto in = test::to_device(x, 8, 1, H, W);
  auto out = test::to_device(r, 33, 1, H, W);
  const std::size_t ws = conv.workspace_floats(H, W);
  auto work = test::device_zeros(int(ws), 1, 1, 1);
  conv.run(rt, in.view, out.view, &out.view, work.view, "in-place");
  auto d = test::compare(test::from_device(out.view), naive_conv2d(s, x, H, W, w, b, &r, H, W));
  INFO("max err " << d.max_abs << ", max |ref| " << d.max_ref);
  CHECK(d.max_abs <= kRelTol * (1.0 + d.max_ref));
}

TEST_CASE("conv2d_winograd rejects bad specs, shapes and workspaces with InvalidArgument", "[conv2d_winograd]") {
  auto& rt = test::runtime();
  const Conv2dSpec s = spec(4, 6, 1, 1, false);
  std::vector<float> w(6 * 4 * 9), b(6);
  test::expect_invalid([&] { Conv2dWinograd(rt, s, std::vector<float>(10), b); }, "weights");
  test::expect_invalid([&] { Conv2dWinograd(rt, s, w, std::vector<float>(5)); }, "biases");
  Conv2dSpec s2 = s;
  s2.stride = 2;
  test::expect_invalid([&] { Conv2dWinograd(rt, s2, w, b); }, "stride 1");
  test::expect_invalid([&] { Conv2dWinograd(rt, spec(4, 6, 3, 3, false), w, b); }, "dilation 1 or 2");
  test::expect_invalid([&] { Conv2dWinograd(rt, s, w, b, WinogradTiles{64, 1}); }, "GEMM tile");

  Conv2dWinograd conv(rt, s, w, b);
  auto in = test::device_zeros(4, 1, 5, 7);
  auto out = test::device_zeros(6, 1, 5, 7);
  const int ws = int(conv.workspace_floats(5, 7));
  auto work = test::device_zeros(ws, 1, 1, 1);
  CHECK_NOTHROW(conv.validate(in.view, out.view, nullptr, work.view, "ok"));
  auto wrong_cin = test::device_zeros(3, 1, 5, 7);
  test::expect_invalid([&] { conv.validate(wrong_cin.view, out.view, nullptr, work.view, "layer_x"); }, "layer_x");
  auto wrong_hw = test::device_zeros(6, 1, 5, 6);
  test::expect_invalid([&] { conv.validate(in.view, wrong_hw.view, nullptr, work.view, "layer_y"); }, "6x1x5x7");
  test::expect_invalid([&] { conv.validate(in.view, out.view, &wrong_hw.view, work.view, "res"); }, "residual");
  auto small = test::device_zeros(ws - 1, 1, 1, 1);
  test::expect_invalid([&] { conv.validate(in.view, out.view, nullptr, small.view, "ws"); }, "workspace has");
  // A workspace that overlaps the output.
  auto both = test::device_zeros(224 + ws, 1, 1, 1);
  TensorView out_part{&both.buffer, 0, 6, 1, 5, 7}, ws_part{&both.buffer, 208, ws, 1, 1, 1};
  test::expect_invalid([&] { conv.validate(in.view, out_part, nullptr, ws_part, "ovl"); }, "overlaps output");
  TensorView ws_odd{&both.buffer, 220, ws, 1, 1, 1};
  test::expect_invalid([&] { conv.validate(in.view, out_part, nullptr, ws_odd, "odd"); }, "multiple of 16");
  TensorView ws_after{&both.buffer, 224, ws, 1, 1, 1};
  CHECK_NOTHROW(conv.validate(in.view, out_part, nullptr, ws_after, "disjoint"));
  // Input smaller than the dilated kernel.
  Conv2dWinograd p0(rt, spec(4, 6, 2, 0, false), w, b);
  auto tiny = test::device_zeros(4, 1, 4, 7);
  test::expect_invalid([&] { p0.validate(tiny.view, out.view, nullptr, work.view, "tiny"); }, "smaller");
  rt.finish();
}

