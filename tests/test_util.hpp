// Helpers shared by the tests: one runtime on the default (PoCL CPU) device, random data, device
// round trips and an error summary.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include "cl/runtime.hpp"
#include "ops/tensor.hpp"

namespace psmnet::test {

// One runtime for the whole test binary, so kernel builds are shared between test cases.
inline ocl::Runtime& runtime() {
  static ocl::Runtime rt("");
  return rt;
}

inline std::vector<float> random_vector(std::size_t n, std::uint32_t seed, float lo = -1.f, float hi = 1.f) {
  std::mt19937 gen(seed);
  std::uniform_real_distribution<float> dist(lo, hi);
  std::vector<float> v(n);
  for (auto& x : v) x = dist(gen);
  return v;
}

// A device buffer holding `data` and a view of it with the given dims. The view points at this object's
// own buffer, so moves re-point it and copies are forbidden.
struct DeviceTensor {
  cl::Buffer buffer;
  TensorView view;

  DeviceTensor() = default;
  DeviceTensor(const DeviceTensor&) = delete;
  DeviceTensor& operator=(const DeviceTensor&) = delete;
  DeviceTensor(DeviceTensor&& o) noexcept : buffer(std::move(o.buffer)), view(o.view) { view.buffer = &buffer; }
  DeviceTensor& operator=(DeviceTensor&& o) noexcept {
    buffer = std::move(o.buffer);
    view = o.view;
    view.buffer = &buffer;
    return *this;
  }
};

inline DeviceTensor to_device(const std::vector<float>& data, int c, int d, int h, int w) {
  DeviceTensor t;
  t.buffer = runtime().upload(data, CL_MEM_READ_WRITE);
  t.view = TensorView{&t.buffer, 0, c, d, h, w};
  return t;
}

inline DeviceTensor device_zeros(int c, int d, int h, int w) {
  return to_device(std::vector<float>(std::size_t(c) * d * h * w, 0.f), c, d, h, w);
}

inline std::vector<float> from_device(const TensorView& v) {
  std::vector<float> out(v.elements());
  runtime().read(*v.buffer, std::size_t(v.offset) * sizeof(float), v.bytes(), out.data());
  return out;
}

struct Diff {
  double max_abs = 0, mean_abs = 0, max_ref = 0;
};

inline Diff compare(const std::vector<float>& got, const std::vector<float>& want) {
  Diff d;
  if (got.size() != want.size() || got.empty()) {
    d.max_abs = INFINITY;
    return d;
  }
  double sum = 0;
  for (std::size_t i = 0; i < got.size(); ++i) {
    double e = std::fabs(double(got[i]) - double(want[i]));
    if (!(e <= d.max_abs)) d.max_abs = std::isnan(e) ? INFINITY : e;
    sum += e;
    d.max_ref = std::max(d.max_ref, std::fabs(double(want[i])));
  }
  d.mean_abs = sum / got.size();
  return d;
}

}  // namespace psmnet::test
