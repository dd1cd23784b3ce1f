#include <catch2/catch.hpp>

#include <cstdint>
#include <functional>
#include <random>
#include <string>

#include "ops/preprocess.hpp"
#include "psmnet/error.hpp"
#include "test_util.hpp"

using namespace psmnet;

using test::expect_invalid;

namespace {

// PSMNet's test script: PIL RGB image -> ToTensor (float(v) / 255) -> Normalize ((x - mean) / std, float32)
// -> F.pad(img, (0, right_pad, top_pad, 0)) with zeros, written out naively from a cv::imread-style BGR array.
std::vector<float> ref_preprocess(const std::vector<std::uint8_t>& bgr, int h, int w, int hp, int wp) {
  const float mean[3] = {0.485f, 0.456f, 0.406f}, stdv[3] = {0.229f, 0.224f, 0.225f};
  const int top = hp - h;
  std::vector<float> out(std::size_t(3) * hp * wp, 0.f);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c) {  // c: R, G, B = bytes 2, 1, 0
        float v = float(bgr[(std::size_t(y) * w + x) * 3 + (2 - c)]) / 255.0f;
        out[(std::size_t(c) * hp + y + top) * wp + x] = (v - mean[c]) / stdv[c];
      }
  return out;
}

std::vector<std::uint8_t> random_image(int h, int w, std::uint32_t seed) {
  std::mt19937 gen(seed);
  std::uniform_int_distribution<int> dist(0, 255);
  std::vector<std::uint8_t> img(std::size_t(h) * w * 3);
  for (auto& b : img) b = std::uint8_t(dist(gen));
  img[0] = 0;  // both extremes present
  img[1] = 255;
  return img;
}

}  // namespace

TEST_CASE("preprocess pads to multiples of 16 at the top and the right", "[misc][preprocess]") {
  auto p = ops::Preprocess::padded_size(37, 50);
  CHECK(p.hp == 48);
  CHECK(p.wp == 64);
  CHECK(p.top_pad == 11);
  CHECK(p.right_pad == 14);
  auto q = ops::Preprocess::padded_size(368, 1232);  // already multiples: no padding
  CHECK((q.hp == 368 && q.wp == 1232 && q.top_pad == 0 && q.right_pad == 0));
  auto r = ops::Preprocess::padded_size(1, 17);
  CHECK((r.hp == 16 && r.wp == 32 && r.top_pad == 15 && r.right_pad == 15));
}

TEST_CASE("preprocess matches ToTensor + Normalize + pad exactly", "[misc][kernel][preprocess][oclgrind]") {
  auto& rt = test::runtime();
  ops::Preprocess pre(rt);
  const struct {
    int h, w;
  } sizes[] = {{37, 50}, {32, 16}, {1, 1}};
  for (const auto& s : sizes) {
    CAPTURE(s.h, s.w);
    auto img = random_image(s.h, s.w, 17 + s.w);
    cl::Buffer bytes = rt.upload(img);
    auto p = ops::Preprocess::padded_size(s.h, s.w);
    // NaN garbage first: the op must write every element, padding included.
    auto out = test::to_device(std::vector<float>(std::size_t(3) * p.hp * p.wp, NAN), 3, 1, p.hp, p.wp);
    pre.run(rt, bytes, s.h, s.w, out.view, "preprocess");
    auto got = test::from_device(out.view);
    auto want = ref_preprocess(img, s.h, s.w, p.hp, p.wp);
    // The same float operations as PyTorch (via the host-computed table): bitwise equal, padding exactly 0.
    CHECK(got == want);
    // Pixel (0, 0) has B = 0 and G = 255 (random_image): (0 - 0.406) / 0.225 and (1 - 0.456) / 0.224.
    CHECK(got[(std::size_t(2) * p.hp + p.top_pad) * p.wp] == Approx(-1.8044444).epsilon(1e-6));
    CHECK(got[(std::size_t(1) * p.hp + p.top_pad) * p.wp] == Approx(2.4285714).epsilon(1e-6));
    int pad_nonzero = 0;
    for (int c = 0; c < 3; ++c)
      for (int y = 0; y < p.hp; ++y)
        for (int x = 0; x < p.wp; ++x)
          if (y < p.top_pad || x >= s.w) pad_nonzero += got[(std::size_t(c) * p.hp + y) * p.wp + x] != 0.f;
    CHECK(pad_nonzero == 0);
  }
}

TEST_CASE("preprocess writes at an output offset", "[misc][kernel][preprocess]") {
  auto& rt = test::runtime();
  ops::Preprocess pre(rt);
  const int h = 20, w = 9, n = 3 * 32 * 16;
  auto img = random_image(h, w, 3);
  cl::Buffer bytes = rt.upload(img);
  auto big = test::to_device(std::vector<float>(std::size_t(n + 10), 8.f), 1, 1, 1, n + 10);
  TensorView out{&big.buffer, 6, 3, 1, 32, 16};
  pre.run(rt, bytes, h, w, out, "preprocess offset");
  auto all = test::from_device(big.view);
  CHECK(std::vector<float>(all.begin() + 6, all.begin() + 6 + n) == ref_preprocess(img, h, w, 32, 16));
  CHECK(std::count(all.begin(), all.begin() + 6, 8.f) == 6);
  CHECK(std::count(all.begin() + 6 + n, all.end(), 8.f) == 4);
}

TEST_CASE("preprocess rejects bad sizes", "[misc][preprocess]") {
  auto& rt = test::runtime();
  ops::Preprocess pre(rt);
  cl::Buffer bytes = rt.upload(std::vector<std::uint8_t>(37 * 50 * 3, 0));
  auto out = test::device_zeros(3, 1, 48, 64);
  auto out_unpadded = test::device_zeros(3, 1, 37, 50);
  auto out_c = test::device_zeros(1, 1, 48, 64);
  expect_invalid([&] { ops::Preprocess::padded_size(0, 5); }, "must be positive");
  expect_invalid([&] { pre.validate(bytes, 37, 50, out_unpadded.view, "left image"); }, "left image");
  expect_invalid([&] { pre.validate(bytes, 37, 50, out_unpadded.view, "left image"); }, "3x1x48x64");
  expect_invalid([&] { pre.validate(bytes, 37, 50, out_c.view, "p2"); }, "1x1x48x64");
  expect_invalid([&] { pre.validate(bytes, 38, 50, out.view, "p3"); }, "needs 5700");
  expect_invalid([&] { pre.validate(bytes, -1, 50, out.view, "p4"); }, "must be positive");
  expect_invalid([&] { pre.validate(out.buffer, 8, 8, TensorView{&out.buffer, 0, 3, 1, 16, 16}, "p5"); },
                 "overlaps");
}
