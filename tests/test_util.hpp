// Helpers shared by the tests: one runtime on the test device (PSMNET_TEST_DEVICE, else the default PoCL
// CPU device), random data, device round trips and an error summary.
#pragma once
#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <functional>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "selftest/references.hpp"
#include "checkpoint/checkpoint.hpp"
#include "cl/runtime.hpp"
#include "model/architecture.hpp"
#include "ops/random_vector.hpp"
#include "ops/half.hpp"
#include "ops/tensor.hpp"
#include "psmnet/error.hpp"
#include "selftest/references.hpp"

namespace psmnet::test {

// The device the OpenCL tests run on: PSMNET_TEST_DEVICE (a --device selector such as "Intel(R) OpenCL"; CTest's
// per-device runs set it), else "" = the default device.
// Sets an environment variable for one scope, then puts back what was there (or unsets it).
struct ScopedEnv {
  std::string name;
  bool had = false;
  std::string old;
  ScopedEnv(const std::string& n, const std::string& v) : name(n) {
    if (const char* o = std::getenv(n.c_str())) had = true, old = o;
    setenv(n.c_str(), v.c_str(), 1);
  }
  ~ScopedEnv() { had ? (void)setenv(name.c_str(), old.c_str(), 1) : (void)unsetenv(name.c_str()); }
  ScopedEnv(const ScopedEnv&) = delete;
  ScopedEnv& operator=(const ScopedEnv&) = delete;
};

inline std::string device_selector() {
  const char* s = std::getenv("PSMNET_TEST_DEVICE");
  return s ? s : "";
}

// Where the one shared runtime lives. tests/main.cpp empties it before main returns: a runtime released
// during static destruction, after the ICD's own teardown (Oclgrind's), corrupted the heap.
inline std::unique_ptr<ocl::Runtime>& runtime_slot() {
  static std::unique_ptr<ocl::Runtime> rt;
  return rt;
}

// One runtime for the whole test binary on device_selector(), so kernel builds are shared between test
// cases.
inline ocl::Runtime& runtime() {
  auto& rt = runtime_slot();
  if (!rt) rt = std::make_unique<ocl::Runtime>(device_selector());
  return *rt;
}

using psmnet::random_vector;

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

// fp16 storage: `data` rounded to half (round to nearest even) in a half buffer, and a Storage::Half view.
inline DeviceTensor to_device_half(const std::vector<float>& data, int c, int d, int h, int w) {
  DeviceTensor t;
  t.buffer = runtime().upload(ops::halves_from_floats(data), CL_MEM_READ_WRITE);
  t.view = TensorView{&t.buffer, 0, c, d, h, w, Storage::Half};
  return t;
}
inline DeviceTensor device_zeros_half(int c, int d, int h, int w) {
  return to_device_half(std::vector<float>(std::size_t(c) * d * h * w, 0.f), c, d, h, w);
}

// What fp16 storage keeps of each value: the inputs a reference must be fed to match a half-storage op.
inline std::vector<float> rounded_to_half(std::vector<float> v) {
  for (float& x : v) x = ops::round_to_half(x);
  return v;
}

// The worst ratio |got - want| / tol over the elements, for an op whose output is stored as half and whose
// reference `want` was fed the same half-rounded inputs. The kernel computes y in float (|y - want| <=
// fp32_tol, the op's float32 tolerance) and stores half(y); round to nearest even moves y by at most
// 2^-11 |y| (half keeps 11 significant bits), or 2^-25 below the normal range. So
// tol = 2^-11 * (|want| + fp32_tol) + fp32_tol + 2^-25; the check is ratio <= 1.
inline double half_output_ratio(const std::vector<float>& got, const std::vector<float>& want, double fp32_tol) {
  if (got.size() != want.size() || got.empty()) return INFINITY;
  double worst = 0;
  for (std::size_t i = 0; i < got.size(); ++i) {
    const double tol = std::ldexp(std::fabs(double(want[i])) + fp32_tol, -11) + fp32_tol + std::ldexp(1.0, -25);
    const double r = std::fabs(double(got[i]) - double(want[i])) / tol;
    if (!(r <= worst)) worst = std::isnan(r) ? INFINITY : r;
  }
  return worst;
}

inline std::vector<float> from_device(const TensorView& v) {
  if (v.storage == Storage::Half) {
    std::vector<std::uint16_t> h(v.elements());
    runtime().read(*v.buffer, std::size_t(v.offset) * 2, v.bytes(), h.data());
    return ops::floats_from_halves(h);
  }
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

// A checkpoint with every tensor the architecture expects, filled with a simple pattern (running_var 2,
// everything else 0.5), for tests of the checks made at load.
inline Checkpoint complete_checkpoint(psmnet::Architecture arch) {
  Checkpoint c;
  for (auto& [key, shape] : model::expected_tensors(arch)) {
    HostTensor t;
    std::size_t n = 1;
    for (auto d : shape) {
      t.shape.push_back(d);
      n *= std::size_t(d);
    }
    t.data.assign(n, key.find("running_var") != std::string::npos ? 2.0f : 0.5f);
    c.tensors[key] = t;
  }
  return c;
}

// Channels [c0, c0 + c) of a total_c x d x h x w tensor otherwise filled with a sentinel: the output view
// of an op that writes a channel slice (a concatenation), and what it must leave as it was.
struct SentinelSlice {
  static constexpr float kSentinel = -12345.5f;
  DeviceTensor whole;
  TensorView view;
  std::size_t begin, end;  // the slice's elements in the whole tensor
  SentinelSlice(int total_c, int c0, int c, int h, int w, int d = 1, Storage storage = Storage::Float)
      : whole(storage == Storage::Half
                  ? to_device_half(std::vector<float>(std::size_t(total_c) * d * h * w, kSentinel), total_c, d, h, w)
                  : to_device(std::vector<float>(std::size_t(total_c) * d * h * w, kSentinel), total_c, d, h, w)),
        view{&whole.buffer, c0 * d * h * w, c, d, h, w, storage},
        begin(std::size_t(c0) * d * h * w),
        end(std::size_t(c0 + c) * d * h * w) {}
  // Writes `values` (the slice's size) into the slice, as stored (a residual the op adds in place).
  void fill(const std::vector<float>& values) const {
    if (view.storage == Storage::Half) {
      const std::vector<std::uint16_t> h = ops::halves_from_floats(values);
      runtime().write(whole.buffer, begin * 2, h.size() * 2, h.data());
    } else {
      runtime().write(whole.buffer, begin * sizeof(float), values.size() * sizeof(float), values.data());
    }
  }
  // The slice's values, and how many elements outside it no longer hold the sentinel (must be 0).
  std::vector<float> slice() const {
    const std::vector<float> all = from_device(whole.view);
    return std::vector<float>(all.begin() + std::ptrdiff_t(begin), all.begin() + std::ptrdiff_t(end));
  }
  std::size_t touched_outside() const {
    const std::vector<float> all = from_device(whole.view);
    const float sentinel = whole.view.storage == Storage::Half ? ops::round_to_half(kSentinel) : kSentinel;
    std::size_t n = 0;
    for (std::size_t i = 0; i < all.size(); ++i) n += (i < begin || i >= end) && all[i] != sentinel;
    return n;
  }
};

// f must throw psmnet::Error(InvalidArgument) whose message contains needle.
inline void expect_invalid(const std::function<void()>& f, const std::string& needle) {
  try {
    f();
    FAIL("expected InvalidArgument containing '" << needle << "'");
  } catch (const Error& e) {
    CHECK(e.code() == ErrorCode::InvalidArgument);
    CHECK_THAT(e.what(), Catch::Contains(needle));
  }
}

// One axis of PyTorch's linear interpolation: the host references' (src/selftest/references).
using Tap = selftest::LinearTap;
inline Tap ref_tap(int dst, int in, int out, bool align) { return selftest::linear_tap(dst, in, out, align); }

}  // namespace psmnet::test
