#include <catch2/catch.hpp>

#include <chrono>
#include <functional>
#include <string>

#include "ops/cost_volume.hpp"
#include "psmnet/error.hpp"
#include "test_util.hpp"

using namespace psmnet;

using test::expect_invalid;

namespace {

// The reference's loop: cost = zeros(2C, D, H, W); for i: cost[:C, i, :, i:] = left[:, :, i:];
// cost[C:, i, :, i:] = right[:, :, :W-i].
std::vector<float> ref_cost_volume(const std::vector<float>& left, const std::vector<float>& right, int c, int d,
                                   int h, int w) {
  std::vector<float> cost(std::size_t(2 * c) * d * h * w, 0.f);
  auto at = [&](int ch, int i, int y, int x) -> float& {
    return cost[((std::size_t(ch) * d + i) * h + y) * w + x];
  };
  for (int i = 0; i < d; ++i)
    for (int ch = 0; ch < c; ++ch)
      for (int y = 0; y < h; ++y)
        for (int x = i; x < w; ++x) {
          at(ch, i, y, x) = left[(std::size_t(ch) * h + y) * w + x];
          at(c + ch, i, y, x) = right[(std::size_t(ch) * h + y) * w + x - i];
        }
  return cost;
}

}  // namespace

TEST_CASE("cost volume matches the reference loop, zeros where x < d", "[misc][kernel][cost_volume][oclgrind]") {
  auto& rt = test::runtime();
  struct Case {
    int c, d, h, w;
  };
  // W smaller than D (whole slices zero), W just above D, wider maps where the x = d boundary falls inside
  // and outside 16-wide chunks. chunks 0 = device default (a row on the CPU), 1 = the GPU layout, 2 = between.
  const Case cases[] = {{3, 6, 4, 4}, {2, 5, 3, 7}, {4, 12, 5, 29}, {1, 1, 2, 3}, {2, 20, 3, 70}};
  for (int chunks : {0, 1, 2})
  for (const Case& t : cases) {
    CAPTURE(chunks, t.c, t.d, t.h, t.w);
    ops::CostVolume cv(rt, chunks);
    auto l = test::random_vector(std::size_t(t.c) * t.h * t.w, 1 + t.w, 0.5f, 1.5f);  // nonzero: zeros are from x < d
    auto r = test::random_vector(std::size_t(t.c) * t.h * t.w, 2 + t.w, -1.5f, -0.5f);
    auto left = test::to_device(l, t.c, 1, t.h, t.w);
    auto right = test::to_device(r, t.c, 1, t.h, t.w);
    // Garbage in the output first: the op must write every element, zeros included.
    auto out = test::to_device(std::vector<float>(std::size_t(2 * t.c) * t.d * t.h * t.w, 99.f), 2 * t.c, t.d,
                               t.h, t.w);
    cv.run(rt, left.view, right.view, out.view, "cost");
    CHECK(test::from_device(out.view) == ref_cost_volume(l, r, t.c, t.d, t.h, t.w));  // a copy: bitwise
  }
}

TEST_CASE("cost volume honours view offsets", "[misc][kernel][cost_volume]") {
  auto& rt = test::runtime();
  ops::CostVolume cv(rt);
  const int c = 2, d = 3, h = 3, w = 5, n = c * h * w;
  auto both = test::random_vector(std::size_t(2 * n + 3), 9);  // left at 1, right at n + 3: one buffer
  auto feat = test::to_device(both, 1, 1, 1, int(both.size()));
  TensorView left{&feat.buffer, 1, c, 1, h, w}, right{&feat.buffer, n + 3, c, 1, h, w};
  const int vol = 2 * c * d * h * w;
  auto big = test::to_device(std::vector<float>(std::size_t(vol + 10), 5.f), 1, 1, 1, vol + 10);
  TensorView out{&big.buffer, 4, 2 * c, d, h, w};
  cv.run(rt, left, right, out, "cost offsets");
  auto all = test::from_device(big.view);
  std::vector<float> l(both.begin() + 1, both.begin() + 1 + n), r(both.begin() + n + 3, both.begin() + 2 * n + 3);
  auto want = ref_cost_volume(l, r, c, d, h, w);
  CHECK(std::vector<float>(all.begin() + 4, all.begin() + 4 + vol) == want);
  CHECK(std::count(all.begin(), all.begin() + 4, 5.f) == 4);
  CHECK(std::count(all.begin() + 4 + vol, all.end(), 5.f) == 6);
}

TEST_CASE("cost volume rejects bad shapes", "[misc][cost_volume]") {
  auto& rt = test::runtime();
  ops::CostVolume cv(rt);
  auto l = test::device_zeros(2, 1, 3, 5);
  auto r_wrong = test::device_zeros(2, 1, 3, 6);
  auto out = test::device_zeros(4, 3, 3, 5);
  auto out_c = test::device_zeros(2, 3, 3, 5);
  auto out_w = test::device_zeros(4, 3, 3, 4);
  auto l3d = test::device_zeros(2, 2, 3, 5);
  expect_invalid([&] { cv.validate(l.view, r_wrong.view, out.view, "cv1"); }, "cv1");
  expect_invalid([&] { cv.validate(l.view, r_wrong.view, out.view, "cv1"); }, "2x1x3x6");
  expect_invalid([&] { cv.validate(l.view, l.view, out_c.view, "cv2"); }, "must be 4xDx3x5");
  expect_invalid([&] { cv.validate(l.view, l.view, out_w.view, "cv3"); }, "must be 4xDx3x5");
  expect_invalid([&] { cv.validate(l3d.view, l3d.view, out.view, "cv4"); }, "C x 1 x H x W");
  TensorView overlapping{&out.buffer, 0, 2, 1, 3, 5};
  expect_invalid([&] { ops::CostVolume(rt, -1); }, "chunks");
  expect_invalid([&] { cv.validate(overlapping, l.view, out.view, "cv5"); }, "overlaps");
}

