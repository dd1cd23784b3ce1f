#include "cl/peak.hpp"

#include <algorithm>

#include "psmnet/psmnet.hpp"

namespace psmnet::ocl {

namespace {
constexpr int kLanes = 16;      // float16
constexpr std::size_t kOtherCpuItemsPerUnit = 64, kOtherCpuLocal = 16;

}  // namespace

std::vector<int> peak_chains(const DeviceInfo& info) {
  // A float16 chain takes 16 / w registers of a w-float SIMD unit. 12 registers of chains cover the FMA
  // latency of two pipes and leave room for the constants in a 16-register file (AVX2: 6 float16 chains;
  // 8, as before, needed all 16 ymm and spilled: 110 of 191 GFLOP/s on a Zen 3). AVX-512 (32 zmm) gets
  // 12 chains; 8 is always tried too, it was right on AVX-512 and on the GPU class.
  const int w = info.native_float_width >= 1 && info.native_float_width <= 16 ? int(info.native_float_width) : 16;
  const int chains = std::max(2, 12 * w / 16);
  if (chains == 8) return {8};
  return {chains, 8};
}

PeakShape peak_shape(const DeviceInfo& info) {
  const std::size_t units = std::max(1u, info.compute_units);
  if (!info.is_cpu) {
    // GPU: many full work-groups per compute unit so every lane of every unit is busy.
    const std::size_t local = std::min<std::size_t>(256, std::max<std::size_t>(1, info.max_work_group_size));
    return {units * local * 16, local};
  }
  // PoCL: a few single-item work-groups per core (each item already fills the SIMD lanes; PoCL runs a
  // work-group per task). Other CPU runtimes (Intel's) vectorise across the work-items of a group and
  // schedule groups as tasks: 64 work-items per core in groups of 16, so every core has several groups.
  if (info.platform.find("Portable Computing Language") != std::string::npos) return {units * 8, 1};
  return {units * kOtherCpuItemsPerUnit, kOtherCpuLocal};
}

PeakMeasurement measure_fma(Runtime& rt, std::size_t global, std::size_t local, int chains, int launches) {
  if (!rt.profiling()) throw Error(ErrorCode::InvalidArgument, "measure_fma_peak needs a profiling runtime");
  cl::Kernel k = rt.kernel("peak", "fma_peak", "-DNACC=" + std::to_string(chains));
  cl::Buffer out = rt.alloc(global * sizeof(float));
  auto launch = [&](int iters) {
    set_args(k, "fma_peak", out, cl_int(iters), 0.999999f, 1e-6f);
    rt.take_profile();
    rt.enqueue(k, cl::NDRange(global), local ? cl::NDRange(local) : cl::NullRange, "fma_peak");
    rt.finish();
    auto p = rt.take_profile();
    return p.at(0).seconds();
  };
  // Size the launch: grow the loop until one launch takes ~50 ms.
  int iters = 1024;
  double t = launch(iters);
  while (t < 0.05 && iters < (1 << 28)) {
    const double scale = t > 0 ? std::min(16.0, std::max(2.0, 0.05 / t)) : 16.0;
    iters = int(std::min<double>(double(1 << 28), iters * scale));
    t = launch(iters);
  }
  PeakMeasurement m;
  m.flops = double(global) * double(iters) * chains * kLanes * 2.0;
  m.seconds = t;
  for (int i = 0; i < launches; ++i) m.seconds = std::min(m.seconds, launch(iters));
  m.gflops = m.flops / m.seconds * 1e-9;
  return m;
}

PeakMeasurement measure_fma_peak(Runtime& rt, int launches) {
  const PeakShape shape = peak_shape(rt.info());
  PeakMeasurement best;
  for (int chains : peak_chains(rt.info())) {
    PeakMeasurement m = measure_fma(rt, shape.global, shape.local, chains, launches);
    if (m.gflops > best.gflops) best = m;
  }
  return best;
}

}  // namespace psmnet::ocl

namespace psmnet {

PeakReport measure_peak(const std::string& device) {
  ocl::Runtime rt(device, /*profiling=*/true);
  ocl::PeakMeasurement m = ocl::measure_fma_peak(rt);
  return PeakReport{rt.info().index, rt.info().name, m.gflops, m.seconds};
}

}  // namespace psmnet
