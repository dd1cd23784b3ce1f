#include <catch2/catch.hpp>

#include <chrono>
#include <cmath>
#include <functional>
#include <string>

#include "ops/disparity_regression.hpp"
#include "psmnet/error.hpp"
#include "test_util.hpp"

using namespace psmnet;

using test::expect_invalid;

using test::ref_tap;
using test::Tap;

namespace {

struct RefOut {
  std::vector<float> disparity, confidence;
};

// The reference head, the straightforward PyTorch way: cost3 = F.interpolate(cost, [4*D4, 4*H4, 4*W4],
// mode="trilinear") materialised in float (PyTorch's nesting: d outer, then y, then x), then softmax over d
// and sum_d d * p_d in double, then the crop [top_pad:top_pad+out_h, :out_w].
RefOut ref_head(const std::vector<float>& cost, int d4, int h4, int w4, bool align, int top_pad, int out_h,
                int out_w) {
  const int D = 4 * d4, H = 4 * h4, W = 4 * w4;
  std::vector<float> vol(std::size_t(D) * H * W);
  auto c = [&](int k, int y, int x) { return cost[(std::size_t(k) * h4 + y) * w4 + x]; };
  for (int d = 0; d < D; ++d) {
    Tap td = ref_tap(d, d4, D, align);
    for (int y = 0; y < H; ++y) {
      Tap ty = ref_tap(y, h4, H, align);
      for (int x = 0; x < W; ++x) {
        Tap tx = ref_tap(x, w4, W, align);
        auto bil = [&](int k) {
          float t0 = c(k, ty.i0, tx.i0) * tx.l0 + c(k, ty.i0, tx.i1) * tx.l1;
          float t1 = c(k, ty.i1, tx.i0) * tx.l0 + c(k, ty.i1, tx.i1) * tx.l1;
          return t0 * ty.l0 + t1 * ty.l1;
        };
        vol[(std::size_t(d) * H + y) * W + x] = bil(td.i0) * td.l0 + bil(td.i1) * td.l1;
      }
    }
  }
  RefOut r;
  for (int oy = 0; oy < out_h; ++oy)
    for (int ox = 0; ox < out_w; ++ox) {
      const int y = oy + top_pad, x = ox;
      double m = -INFINITY;
      for (int d = 0; d < D; ++d) m = std::max(m, double(vol[(std::size_t(d) * H + y) * W + x]));
      double s = 0, ds = 0, pmax = 0;
      for (int d = 0; d < D; ++d) {
        double e = std::exp(double(vol[(std::size_t(d) * H + y) * W + x]) - m);
        s += e;
        ds += d * e;
        pmax = std::max(pmax, e);
      }
      r.disparity.push_back(float(ds / s));
      r.confidence.push_back(float(pmax / s));
    }
  return r;
}

}  // namespace

TEST_CASE("disparity regression matches the materialised trilinear + softmax reference",
          "[misc][kernel][regression]") {
  auto& rt = test::runtime();
  struct Case {
    int d4, h4, w4, top_pad, out_h, out_w;
  };
  // D4 = 3, 16, 48 (maxdisp 12, 64, 192) and the degenerate 1; crops with top_pad > 0 and out_w < W, and
  // uncropped maps. W4 < 8 and >= 8 (the two coarse-row load paths at 16 px per work-item), out_w not a
  // multiple of 16.
  const Case cases[] = {{3, 4, 5, 3, 12, 17}, {16, 5, 7, 5, 15, 25}, {48, 4, 6, 0, 16, 24},
                        {48, 6, 5, 9, 14, 19}, {16, 3, 13, 2, 9, 50}, {48, 2, 20, 1, 7, 80},
                        {1, 3, 4, 0, 12, 16}};
  // Cost value scales: near-flat softmax (largest summation error), peaked, very peaked (most rescales of
  // the online softmax), and a large offset that overflows exp() without max subtraction.
  const struct {
    float lo, hi;
  } ranges[] = {{-1.f, 1.f}, {-10.f, 10.f}, {-60.f, 60.f}, {990.f, 1010.f}};
  double worst_disp = 0, worst_conf = 0;
  // vec 0 = the device default (16 px per work-item on the CPU); 1 = the GPU layout; 4 and 8 in between.
  for (int vec : {0, 1, 4, 8})
  for (bool align : {false, true}) {
    ops::DisparityRegression head(rt, align, {vec});
    for (const Case& t : cases)
      for (const auto& rg : ranges) {
        CAPTURE(vec, align, t.d4, t.h4, t.w4, t.top_pad, t.out_h, t.out_w, rg.lo, rg.hi);
        auto data = test::random_vector(std::size_t(t.d4) * t.h4 * t.w4, 3 + t.d4 * 7 + t.w4, rg.lo, rg.hi);
        auto cost = test::to_device(data, 1, t.d4, t.h4, t.w4);
        auto disp = test::device_zeros(1, 1, t.out_h, t.out_w);
        auto conf = test::device_zeros(1, 1, t.out_h, t.out_w);
        auto disp_only = test::device_zeros(1, 1, t.out_h, t.out_w);
        head.run(rt, cost.view, 4 * t.d4, t.top_pad, disp.view, &conf.view, "head");
        head.run(rt, cost.view, 4 * t.d4, t.top_pad, disp_only.view, nullptr, "head");
        RefOut want = ref_head(data, t.d4, t.h4, t.w4, align, t.top_pad, t.out_h, t.out_w);
        auto got = test::from_device(disp.view);
        auto dd = test::compare(got, want.disparity);
        auto dc = test::compare(test::from_device(conf.view), want.confidence);
        // 1e-4 px: disparities up to 191 have a float ulp of 1.5e-5, so this is ~7 ulp of the result of a
        // 192-term softmax-weighted mean computed in float (exp is ~1 ulp per term); the reference samples
        // the volume with the kernel's float formulas op for op, so what is left is softmax/sum rounding.
        CHECK(dd.max_abs <= 1e-4);
        CHECK(dc.max_abs <= 1e-6);  // probabilities <= 1: ~8 ulp at 1
        CHECK(test::from_device(disp_only.view) == got);  // the two kernels share the code
        worst_disp = std::max(worst_disp, dd.max_abs);
        worst_conf = std::max(worst_conf, dc.max_abs);
      }
  }
  // Measured on PoCL (AVX-512): worst 4.6e-5 px and 1.8e-7 here; 4.6e-5 px at the full 384 x 1248, maxdisp 192.
  CAPTURE(worst_disp, worst_conf);
  CHECK(worst_disp <= 1e-4);
}

// The same check for Oclgrind (the simulator runs the full case list above in ~5 min): every work-item
// layout and both align modes on the small maps: both coarse-row load paths (W4 < and >= NCOL), a
// partial last vector, D4 = 1; and work-groups of several rows and more work-items than taps (its data-race
// check on the shared tap table).
TEST_CASE("disparity regression: every layout on small maps", "[misc][kernel][regression][oclgrind]") {
  auto& rt = test::runtime();
  struct Case {
    int d4, h4, w4, top_pad, out_h, out_w;
  };
  const Case cases[] = {{3, 4, 5, 3, 12, 17}, {4, 2, 13, 2, 5, 50}, {1, 3, 4, 0, 12, 16}};
  const ops::RegressionTiles tiles[] = {{0, 0, 0}, {1, 0, 0}, {4, 0, 0}, {8, 0, 0}, {16, 4, 2}, {1, 16, 4}, {8, 2, 8}};
  for (const ops::RegressionTiles& tile : tiles) {
    // The GPU class (oclgrind.kernels_gpu_class) refuses vec 8 and 16 for its private-memory budget (the
    // "bad tiles are refused" case checks that): its layouts are the others.
    if (!ops::DisparityRegression::tile_problem(rt.info(), ops::DisparityRegression::resolve(rt.info(), tile)).empty()) {
      CHECK_FALSE(rt.info().is_cpu);
      continue;
    }
    for (bool align : {false, true}) {
      ops::DisparityRegression head(rt, align, tile);
      for (const Case& t : cases) {
        CAPTURE(tile.vec, tile.wg_x, tile.wg_y, align, t.d4, t.h4, t.w4, t.top_pad, t.out_h, t.out_w);
        auto data = test::random_vector(std::size_t(t.d4) * t.h4 * t.w4, 5 + t.d4 * 7 + t.w4, -10.f, 10.f);
        auto cost = test::to_device(data, 1, t.d4, t.h4, t.w4);
        auto disp = test::device_zeros(1, 1, t.out_h, t.out_w);
        auto conf = test::device_zeros(1, 1, t.out_h, t.out_w);
        head.run(rt, cost.view, 4 * t.d4, t.top_pad, disp.view, &conf.view, "head");
        RefOut want = ref_head(data, t.d4, t.h4, t.w4, align, t.top_pad, t.out_h, t.out_w);
        CHECK(test::compare(test::from_device(disp.view), want.disparity).max_abs <= 1e-4);
        CHECK(test::compare(test::from_device(conf.view), want.confidence).max_abs <= 1e-6);
      }
    }
  }
}

TEST_CASE("disparity regression beyond 64 coarse levels matches the reference", "[misc][kernel][regression]") {
  // D4 = 80 (maxdisp 320), 65 (the first deeper than the default build) and 256 (maxdisp 1024, the most the
  // network takes): the kernel is rebuilt for the next multiple of 64 levels.
  auto& rt = test::runtime();
  struct Case {
    int d4, h4, w4, top_pad, out_h, out_w;
  };
  const Case cases[] = {{80, 3, 5, 2, 10, 19}, {65, 2, 9, 0, 8, 36}, {256, 2, 3, 1, 7, 12}};
  for (int vec : {0, 1})
    for (bool align : {false, true}) {
      ops::DisparityRegression head(rt, align, {vec});
      for (const Case& t : cases)
        for (float range : {1.f, 10.f, 60.f}) {
          CAPTURE(vec, align, t.d4, range);
          auto data = test::random_vector(std::size_t(t.d4) * t.h4 * t.w4, 11 + t.d4, -range, range);
          auto cost = test::to_device(data, 1, t.d4, t.h4, t.w4);
          auto disp = test::device_zeros(1, 1, t.out_h, t.out_w);
          auto conf = test::device_zeros(1, 1, t.out_h, t.out_w);
          head.run(rt, cost.view, 4 * t.d4, t.top_pad, disp.view, &conf.view, "deep head");
          RefOut want = ref_head(data, t.d4, t.h4, t.w4, align, t.top_pad, t.out_h, t.out_w);
          // The bounds of the 64-level test, scaled by the disparity range: float ulp at 1023 is 6.1e-5.
          CHECK(test::compare(test::from_device(disp.view), want.disparity).max_abs <= 1e-4 * t.d4 / 48.0);
          CHECK(test::compare(test::from_device(conf.view), want.confidence).max_abs <= 1e-6);
        }
      // Back to a shallow cost after a deep one: still right.
      auto data = test::random_vector(std::size_t(16) * 3 * 4, 5, -10.f, 10.f);
      auto cost = test::to_device(data, 1, 16, 3, 4);
      auto disp = test::device_zeros(1, 1, 12, 16);
      head.run(rt, cost.view, 64, 0, disp.view, nullptr, "shallow head");
      CHECK(test::compare(test::from_device(disp.view), ref_head(data, 16, 3, 4, align, 0, 12, 16).disparity).max_abs <= 1e-4);
    }
}

TEST_CASE("disparity regression: tiles other than the default match the reference", "[misc][kernel][regression]") {
  // Every vector width in one-row groups narrower and wider than the defaults (8 x 1, 64 x 1), groups of
  // several rows (out_h not a multiple of wg_y: surplus rows only fill the tap table), a group larger than
  // D (4 * D4 = 12 taps for 64 work-items) and the largest group the op allows at each width.
  auto& rt = test::runtime();
  const ops::RegressionTiles tiles[] = {{1, 4, 1},  {4, 16, 1}, {8, 8, 2},  {16, 4, 1}, {16, 16, 1},
                                        {16, 2, 8}, {1, 64, 1}, {4, 32, 8}, {16, 64, 1}, {8, 8, 16}};
  struct Case {
    int d4, h4, w4, top_pad, out_h, out_w;
  };
  // A crop with W4 < 8, a wide crop (W4 >= 8), an uncropped map with D4 = 48, and D4 = 80 (the deeper build).
  const Case cases[] = {{3, 4, 5, 3, 12, 17}, {16, 3, 13, 2, 9, 50}, {48, 4, 6, 0, 16, 24}, {80, 3, 5, 2, 10, 19}};
  for (const ops::RegressionTiles& tile : tiles) {
    // The GPU class (oclgrind.kernels_gpu_class) refuses vec 8 and 16 for its private-memory budget (the
    // "bad tiles are refused" case checks that): its layouts are the others.
    if (!ops::DisparityRegression::tile_problem(rt.info(), ops::DisparityRegression::resolve(rt.info(), tile)).empty()) {
      CHECK_FALSE(rt.info().is_cpu);
      continue;
    }
    for (bool align : {false, true}) {
      ops::DisparityRegression head(rt, align, tile);
      CHECK((head.tiles().vec == tile.vec && head.tiles().wg_x == tile.wg_x && head.tiles().wg_y == tile.wg_y));
      for (const Case& t : cases)
        for (float range : {1.f, 60.f}) {
          CAPTURE(tile.vec, tile.wg_x, tile.wg_y, align, t.d4, t.w4, range);
          auto data = test::random_vector(std::size_t(t.d4) * t.h4 * t.w4, 13 + t.d4 + t.w4, -range, range);
          auto cost = test::to_device(data, 1, t.d4, t.h4, t.w4);
          auto disp = test::device_zeros(1, 1, t.out_h, t.out_w);
          auto conf = test::device_zeros(1, 1, t.out_h, t.out_w);
          head.run(rt, cost.view, 4 * t.d4, t.top_pad, disp.view, &conf.view, "tiled head");
          RefOut want = ref_head(data, t.d4, t.h4, t.w4, align, t.top_pad, t.out_h, t.out_w);
          // The bounds of the tests above (scaled by the disparity range past 48 levels, as there).
          CHECK(test::compare(test::from_device(disp.view), want.disparity).max_abs <= 1e-4 * std::max(1.0, t.d4 / 48.0));
          CHECK(test::compare(test::from_device(conf.view), want.confidence).max_abs <= 1e-6);
        }
    }
  }
}

TEST_CASE("disparity regression: the default tile is the fixed launch it replaced, bad tiles are refused",
          "[misc][regression]") {
  ocl::DeviceInfo cpu, gpu;
  cpu.is_cpu = true, cpu.max_work_group_size = 4096;
  gpu.is_cpu = false, gpu.max_work_group_size = 256;
  const ops::RegressionTiles c = ops::DisparityRegression::resolve(cpu, {});
  const ops::RegressionTiles g = ops::DisparityRegression::resolve(gpu, {});
  CHECK((c.vec == 16 && c.wg_x == 8 && c.wg_y == 1));  // CPU: 16 px per work-item, 8 x 1 groups
  CHECK((g.vec == 1 && g.wg_x == 64 && g.wg_y == 1));  // GPU: 1 px, 64 x 1
  CHECK(ops::DisparityRegression::tile_problem(cpu, c).empty());
  CHECK(ops::DisparityRegression::tile_problem(gpu, g).empty());
  // Fields left 0 take the default, the others are kept.
  const ops::RegressionTiles part = ops::DisparityRegression::resolve(cpu, {4, 0, 2});
  CHECK((part.vec == 4 && part.wg_x == 8 && part.wg_y == 2));

  const std::pair<ops::RegressionTiles, const char*> bad[] = {
      {{3, 8, 1}, "'vec' is 3"},
      {{2, 8, 1}, "'vec' is 2"},
      {{16, 3, 1}, "'wg_x' is 3"},
      {{16, 8, 128}, "'wg_y' is 128"},
      {{16, 64, 2}, "covers 2048 pixels (at most 1024)"},  // PoCL's worker stacks (tile_problem)
      {{1, 64, 32}, "covers 2048 pixels"},
  };
  for (const auto& [t, phrase] : bad) {
    CAPTURE(t.vec, t.wg_x, t.wg_y);
    CHECK_THAT(ops::DisparityRegression::tile_problem(cpu, t), Catch::Contains(phrase));
  }
  CHECK_THAT(ops::DisparityRegression::tile_problem(gpu, {1, 32, 16}), Catch::Contains("above the device's 256"));
  CHECK(ops::DisparityRegression::tile_problem(cpu, {1, 32, 16}).empty());
  // A GPU's private memory: vec x 64 levels of floats per work-item must stay under 2 KiB (the nvptx
  // build of vec 8 took 2080 bytes), so vec 8 and 16 are GPU-class problems and CPU tiles.
  CHECK(ops::DisparityRegression::tile_problem(gpu, {4, 64, 1}).empty());
  CHECK_THAT(ops::DisparityRegression::tile_problem(gpu, {8, 32, 1}),
             Catch::Contains("vec 8 keeps 2048 bytes of levels per work-item: no room left in a GPU-class "
                             "device's 2048-byte private-memory budget"));
  CHECK_THAT(ops::DisparityRegression::tile_problem(gpu, {16, 16, 1}), Catch::Contains("vec 16 keeps 4096 bytes"));
  CHECK(ops::DisparityRegression::tile_problem(cpu, {8, 32, 1}).empty());
  auto& rt = test::runtime();
  expect_invalid([&] { ops::DisparityRegression(rt, false, {16, 64, 2}); }, "bad tile vec=16 wg_x=64 wg_y=2");
}

TEST_CASE("disparity regression honours view offsets", "[misc][kernel][regression]") {
  auto& rt = test::runtime();
  const int d4 = 8, h4 = 3, w4 = 4, out_h = 10, out_w = 13, top_pad = 2, n = d4 * h4 * w4, m = out_h * out_w;
  auto data = test::random_vector(std::size_t(n), 77, -5.f, 5.f);
  std::vector<float> padded(5, 0.f);
  padded.insert(padded.end(), data.begin(), data.end());
  auto cost_buf = test::to_device(padded, 1, 1, 1, int(padded.size()));
  TensorView cost{&cost_buf.buffer, 5, 1, d4, h4, w4};
  auto outs = test::to_device(std::vector<float>(std::size_t(2 * m + 7), -1.f), 1, 1, 1, 2 * m + 7);
  TensorView disp{&outs.buffer, 3, 1, 1, out_h, out_w}, conf{&outs.buffer, 3 + m + 2, 1, 1, out_h, out_w};
  ops::DisparityRegression head(rt, false);
  head.run(rt, cost, 4 * d4, top_pad, disp, &conf, "head offsets");
  auto all = test::from_device(outs.view);
  RefOut want = ref_head(data, d4, h4, w4, false, top_pad, out_h, out_w);
  CHECK(test::compare({all.begin() + 3, all.begin() + 3 + m}, want.disparity).max_abs <= 1e-4);
  CHECK(test::compare({all.begin() + 5 + m, all.begin() + 5 + 2 * m}, want.confidence).max_abs <= 1e-6);
  CHECK(std::count(all.begin(), all.begin() + 3, -1.f) == 3);
  CHECK(std::count(all.begin() + 3 + m, all.begin() + 5 + m, -1.f) == 2);
  CHECK(all.back() == -1.f);
}

TEST_CASE("disparity regression rejects bad shapes", "[misc][regression]") {
  auto& rt = test::runtime();
  ops::DisparityRegression head(rt, false);
  auto cost = test::device_zeros(1, 12, 4, 5);  // full res 48 x 16 x 20
  auto disp = test::device_zeros(1, 1, 14, 20);
  auto conf_wrong = test::device_zeros(1, 1, 14, 19);
  auto too_wide = test::device_zeros(1, 1, 14, 21);
  auto two_c = test::device_zeros(2, 12, 4, 5);
  auto deep = test::device_zeros(1, 257, 2, 2);
  auto deep_out = test::device_zeros(1, 1, 8, 8);
  expect_invalid([&] { head.validate(cost.view, 47, 0, disp.view, nullptr, "head1"); }, "head1");
  expect_invalid([&] { head.validate(cost.view, 47, 0, disp.view, nullptr, "head1"); }, "1x12x4x5");
  expect_invalid([&] { head.validate(cost.view, 48, 3, disp.view, nullptr, "h2"); }, "out_h + top_pad <= H");
  expect_invalid([&] { head.validate(cost.view, 48, -1, disp.view, nullptr, "h3"); }, "crop");
  expect_invalid([&] { head.validate(cost.view, 48, 0, too_wide.view, nullptr, "h4"); }, "out_w <= W");
  expect_invalid([&] { head.validate(cost.view, 48, 0, disp.view, &conf_wrong.view, "h5"); }, "confidence");
  expect_invalid([&] { head.validate(two_c.view, 48, 0, disp.view, nullptr, "h6"); }, "1 x D4");
  expect_invalid([&] { head.validate(deep.view, 1028, 0, deep_out.view, nullptr, "h7"); }, "at most 256");
  expect_invalid([&] { head.validate(cost.view, 48, 0, disp.view, &disp.view, "h8"); }, "overlap");
  expect_invalid([&] { head.validate(cost.view, 48, 0, cost.view, nullptr, "h9"); }, "disparity must be");
  expect_invalid([&] { ops::DisparityRegression(rt, false, {3}); }, "'vec' is 3");
}

// Not part of [misc]: the full-size head (D4 = 48, 96 x 312 -> 384 x 1248, maxdisp 192) on the test device,
// with the device's default pixels per work-item. Best of 10 runs (the machine may be shared).
TEST_CASE("disparity regression timing at PSMNet's full size", "[.][perf]") {
  auto& rt = test::runtime();
  const int d4 = 48, h4 = 96, w4 = 312;
  auto cost = test::to_device(test::random_vector(std::size_t(d4) * h4 * w4, 1, -10.f, 10.f), 1, d4, h4, w4);
  auto disp = test::device_zeros(1, 1, 4 * h4, 4 * w4);
  auto conf = test::device_zeros(1, 1, 4 * h4, 4 * w4);
  for (bool align : {false, true})
    for (bool with_conf : {false, true}) {
      ops::DisparityRegression head(rt, align);
      const TensorView* c = with_conf ? &conf.view : nullptr;
      head.run(rt, cost.view, 4 * d4, 0, disp.view, c, "warm");
      rt.finish();
      double best = 1e30, sum = 0;
      const int reps = 10;
      for (int i = 0; i < reps; ++i) {
        auto t0 = std::chrono::steady_clock::now();
        head.run(rt, cost.view, 4 * d4, 0, disp.view, c, "head");
        rt.finish();
        double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        best = std::min(best, ms);
        sum += ms;
      }
      WARN("regression 48x96x312 -> 384x1248, " << head.vec() << " px per work-item, align_corners " << align
                                                 << ", confidence " << with_conf << ": best " << best
                                                 << " ms, mean " << sum / reps << " ms");
    }
}
