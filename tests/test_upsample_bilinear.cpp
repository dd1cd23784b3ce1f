#include <catch2/catch.hpp>

#include <cmath>
#include <functional>
#include <string>

#include "ops/upsample_bilinear.hpp"
#include "psmnet/error.hpp"
#include "test_util.hpp"

using namespace psmnet;

using test::expect_invalid;

using test::ref_tap;
using test::Tap;

namespace {

std::vector<float> ref_upsample(const std::vector<float>& in, int c, int h, int w, int oh, int ow, bool align) {
  std::vector<float> out(std::size_t(c) * oh * ow);
  for (int ch = 0; ch < c; ++ch)
    for (int y = 0; y < oh; ++y) {
      Tap ty = ref_tap(y, h, oh, align);
      for (int x = 0; x < ow; ++x) {
        Tap tx = ref_tap(x, w, ow, align);
        auto at = [&](int yy, int xx) { return in[(std::size_t(ch) * h + yy) * w + xx]; };
        float t0 = at(ty.i0, tx.i0) * tx.l0 + at(ty.i0, tx.i1) * tx.l1;
        float t1 = at(ty.i1, tx.i0) * tx.l0 + at(ty.i1, tx.i1) * tx.l1;
        out[(std::size_t(ch) * oh + y) * ow + x] = t0 * ty.l0 + t1 * ty.l1;
      }
    }
  return out;
}

}  // namespace

TEST_CASE("bilinear upsample reproduces PyTorch on a 2x2 example", "[misc][kernel][upsample]") {
  // torch.nn.functional.interpolate(torch.tensor([[[[1., 2.], [3., 4.]]]]), size=(4, 4), mode="bilinear",
  // align_corners=False / True).
  const std::vector<float> want_false = {1.00f, 1.25f, 1.75f, 2.00f, 1.50f, 1.75f, 2.25f, 2.50f,
                                         2.50f, 2.75f, 3.25f, 3.50f, 3.00f, 3.25f, 3.75f, 4.00f};
  const float t = 1.f / 3.f;
  const std::vector<float> want_true = {1,         1 + t,     1 + 2 * t, 2,         1 + 2 * t, 2,
                                        2 + t,     2 + 2 * t, 2 + t,     2 + 2 * t, 3,         3 + t,
                                        3,         3 + t,     3 + 2 * t, 4};
  auto& rt = test::runtime();
  auto in = test::to_device({1, 2, 3, 4}, 1, 1, 2, 2);
  for (bool align : {false, true}) {
    CAPTURE(align);
    ops::UpsampleBilinear up(rt, align);
    auto out = test::device_zeros(1, 1, 4, 4);
    up.run(rt, in.view, out.view, "up");
    CHECK(test::compare(test::from_device(out.view), align ? want_true : want_false).max_abs <= 1e-6);
  }
}

TEST_CASE("bilinear upsample matches a naive reference", "[misc][kernel][upsample][oclgrind]") {
  auto& rt = test::runtime();
  struct Case {
    int c, h, w, oh, ow;
  };
  // 1xN and Nx1 inputs, odd sizes, PSMNet's SPP x8, equal sizes (copy), a downscale and a 1x1 output.
  const Case cases[] = {{2, 1, 5, 3, 11}, {2, 4, 1, 9, 3},  {3, 5, 7, 13, 29}, {2, 3, 9, 24, 72},
                        {1, 6, 8, 6, 8},  {1, 9, 9, 4, 5},  {2, 3, 4, 1, 1},   {1, 1, 1, 5, 7}};
  for (bool align : {false, true}) {
    ops::UpsampleBilinear up(rt, align);
    for (const Case& t : cases) {
      CAPTURE(align, t.c, t.h, t.w, t.oh, t.ow);
      auto data = test::random_vector(std::size_t(t.c) * t.h * t.w, 11 + t.h * 31 + t.w);
      auto in = test::to_device(data, t.c, 1, t.h, t.w);
      auto out = test::device_zeros(t.c, 1, t.oh, t.ow);
      up.run(rt, in.view, out.view, "up");
      // Same float formulas as the kernel; the only freedom left is the device's float rounding.
      CHECK(test::compare(test::from_device(out.view), ref_upsample(data, t.c, t.h, t.w, t.oh, t.ow, align))
                .max_abs <= 1e-6);
    }
  }
}

TEST_CASE("bilinear upsample writes into a channel slice and leaves the rest alone", "[misc][kernel][upsample]") {
  auto& rt = test::runtime();
  const int c = 3, h = 3, w = 5, oh = 11, ow = 17, total_c = 8, c0 = 4;
  auto data = test::random_vector(std::size_t(c) * h * w, 5);
  auto in = test::to_device(data, c, 1, h, w);
  for (bool align : {false, true}) {
    CAPTURE(align);
    ops::UpsampleBilinear up(rt, align);
    auto big = test::to_device(std::vector<float>(std::size_t(total_c) * oh * ow, -7.f), total_c, 1, oh, ow);
    TensorView slice{&big.buffer, c0 * oh * ow, c, 1, oh, ow};
    up.run(rt, in.view, slice, "up slice");
    auto all = test::from_device(big.view);
    auto want = ref_upsample(data, c, h, w, oh, ow, align);
    int bad = 0;
    for (std::size_t i = 0; i < all.size(); ++i) {
      const int ch = int(i / (oh * ow));
      if (ch >= c0 && ch < c0 + c)
        bad += !(std::fabs(all[i] - want[i - std::size_t(c0) * oh * ow]) <= 1e-6);
      else
        bad += all[i] != -7.f;
    }
    CHECK(bad == 0);
  }
}

TEST_CASE("bilinear upsample rejects bad shapes", "[misc][upsample]") {
  auto& rt = test::runtime();
  ops::UpsampleBilinear up(rt, false);
  auto in = test::device_zeros(4, 1, 3, 5);
  auto out = test::device_zeros(4, 1, 12, 20);
  auto wrong_c = test::device_zeros(3, 1, 12, 20);
  auto vol = test::device_zeros(4, 2, 3, 5);
  expect_invalid([&] { up.validate(in.view, wrong_c.view, "spp_up"); }, "spp_up");
  expect_invalid([&] { up.validate(in.view, wrong_c.view, "spp_up"); }, "3x1x12x20");
  expect_invalid([&] { up.validate(vol.view, out.view, "u2"); }, "d == 1");
  TensorView past_end = out.view;
  past_end.offset = 4;
  expect_invalid([&] { up.validate(in.view, past_end, "u3"); }, "does not fit");
  TensorView zero_w = out.view;
  zero_w.w = 0;
  expect_invalid([&] { up.validate(in.view, zero_w, "u4"); }, "positive dims");
  TensorView into_input{&in.buffer, 0, 4, 1, 2, 2};
  expect_invalid([&] { up.validate(in.view, into_input, "u5"); }, "overlaps");
}
