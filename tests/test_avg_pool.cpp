#include <catch2/catch.hpp>

#include <functional>
#include <string>

#include "ops/avg_pool.hpp"
#include "psmnet/error.hpp"
#include "test_util.hpp"

using namespace psmnet;

using test::expect_invalid;

namespace {

// PyTorch AvgPool2d(k, stride=k), no padding, floor mode; double accumulation.
std::vector<float> ref_avg_pool(const std::vector<float>& in, int c, int h, int w, int k) {
  const int oh = h / k, ow = w / k;
  std::vector<float> out(std::size_t(c) * oh * ow);
  for (int ch = 0; ch < c; ++ch)
    for (int oy = 0; oy < oh; ++oy)
      for (int ox = 0; ox < ow; ++ox) {
        double s = 0;
        for (int y = oy * k; y < oy * k + k; ++y)
          for (int x = ox * k; x < ox * k + k; ++x) s += in[(std::size_t(ch) * h + y) * w + x];
        out[(std::size_t(ch) * oh + oy) * ow + ox] = float(s / (double(k) * k));
      }
  return out;
}

}  // namespace

TEST_CASE("avg pool matches a naive reference on sizes that do not divide", "[misc][kernel][avg_pool][oclgrind]") {
  auto& rt = test::runtime();
  struct Case {
    int c, h, w, k;
  };
  // 70x150: k 8/16/32/64 leave partial edge windows (dropped); 64x100 with k 64 is a 1-cell output;
  // k 3, 6 and 12 take the scalar and float4 row paths of the kernel.
  const Case cases[] = {{3, 70, 150, 8},  {2, 70, 150, 16}, {2, 70, 150, 32}, {2, 70, 150, 64},
                        {1, 64, 100, 64}, {2, 17, 23, 3},   {1, 13, 20, 6},   {2, 30, 40, 12}};
  for (const Case& t : cases) {
    CAPTURE(t.c, t.h, t.w, t.k);
    ops::AvgPool2d pool(rt, t.k);
    auto data = test::random_vector(std::size_t(t.c) * t.h * t.w, 100 + t.k + t.h);
    auto in = test::to_device(data, t.c, 1, t.h, t.w);
    auto out = test::device_zeros(t.c, 1, pool.out_size(t.h), pool.out_size(t.w));
    pool.run(rt, in.view, out.view, "pool");
    auto want = ref_avg_pool(data, t.c, t.h, t.w, t.k);
    auto d = test::compare(test::from_device(out.view), want);
    CHECK(d.max_abs <= 1e-6);  // means of values in [-1, 1]: float sums of <= 4096 terms are ~1e-7 off
  }
}

TEST_CASE("avg pool writes into a channel slice and leaves the rest alone", "[misc][kernel][avg_pool]") {
  auto& rt = test::runtime();
  ops::AvgPool2d pool(rt, 16);
  const int c = 2, h = 40, w = 50, oh = 2, ow = 3, total_c = 5, c0 = 2;
  auto data = test::random_vector(std::size_t(c) * h * w, 7);
  auto in = test::to_device(data, c, 1, h, w);
  auto big = test::to_device(std::vector<float>(std::size_t(total_c) * oh * ow, 42.f), total_c, 1, oh, ow);
  TensorView slice{&big.buffer, c0 * oh * ow, c, 1, oh, ow};
  pool.run(rt, in.view, slice, "pool slice");
  auto all = test::from_device(big.view);
  auto want = ref_avg_pool(data, c, h, w, 16);
  for (std::size_t i = 0; i < all.size(); ++i) {
    const int ch = int(i / (oh * ow));
    if (ch >= c0 && ch < c0 + c)
      CHECK(std::fabs(all[i] - want[i - c0 * oh * ow]) <= 1e-6);
    else
      CHECK(all[i] == 42.f);
  }
}

TEST_CASE("avg pool rejects bad shapes", "[misc][avg_pool]") {
  auto& rt = test::runtime();
  expect_invalid([&] { ops::AvgPool2d(rt, 0); }, "window size");
  ops::AvgPool2d pool(rt, 8);
  auto in = test::device_zeros(2, 1, 20, 30);
  auto ok = test::device_zeros(2, 1, 2, 3);
  auto wrong_hw = test::device_zeros(2, 1, 3, 3);
  auto wrong_c = test::device_zeros(1, 1, 2, 3);
  auto small = test::device_zeros(2, 1, 7, 30);
  auto vol = test::device_zeros(2, 2, 20, 30);
  expect_invalid([&] { pool.validate(in.view, wrong_hw.view, "spp1"); }, "spp1");
  expect_invalid([&] { pool.validate(in.view, wrong_hw.view, "spp1"); }, "2x1x3x3");
  expect_invalid([&] { pool.validate(in.view, wrong_c.view, "spp2"); }, "spp2");
  expect_invalid([&] { pool.validate(small.view, ok.view, "spp3"); }, "smaller than one window");
  expect_invalid([&] { pool.validate(vol.view, ok.view, "spp4"); }, "d == 1");
  TensorView past_end = ok.view;
  past_end.offset = 1;
  expect_invalid([&] { pool.validate(in.view, past_end, "spp5"); }, "does not fit");
  TensorView no_buffer = ok.view;
  no_buffer.buffer = nullptr;
  expect_invalid([&] { pool.validate(in.view, no_buffer, "spp6"); }, "no buffer");
  TensorView inside_in{&in.buffer, 0, 2, 1, 2, 3};
  expect_invalid([&] { pool.validate(in.view, inside_in, "spp7"); }, "overlaps");
}
