#include "cl/peak.hpp"

#include <algorithm>

#include "psmnet/psmnet.hpp"

namespace psmnet::ocl {

namespace {
constexpr int kChains = 8;      // NACC in peak.cl
constexpr int kLanes = 16;      // float16

}  // namespace

PeakMeasurement measure_fma_peak(Runtime& rt, int launches) {
  if (!rt.profiling()) throw Error(ErrorCode::InvalidArgument, "measure_fma_peak needs a profiling runtime");
  const DeviceInfo& info = rt.info();
  const std::size_t units = std::max(1u, info.compute_units);
  // CPU: a few single-item work-groups per core (each item already fills the SIMD lanes); GPU: many
  // full work-groups per compute unit so every lane of every unit is busy.
  const std::size_t local = info.is_cpu ? 1 : std::min<std::size_t>(256, std::max<std::size_t>(1, info.max_work_group_size));
  const std::size_t global = info.is_cpu ? units * 8 : units * local * 16;
  cl::Kernel k = rt.kernel("peak", "fma_peak", "-DNACC=" + std::to_string(kChains));
  cl::Buffer out = rt.alloc(global * sizeof(float));
  auto launch = [&](int iters) {
    set_args(k, "fma_peak", out, cl_int(iters), 0.999999f, 1e-6f);
    rt.take_profile();
    rt.enqueue(k, cl::NDRange(global), cl::NDRange(local), "fma_peak");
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
  m.flops = double(global) * double(iters) * kChains * kLanes * 2.0;
  m.seconds = t;
  for (int i = 0; i < launches; ++i) m.seconds = std::min(m.seconds, launch(iters));
  m.gflops = m.flops / m.seconds * 1e-9;
  return m;
}

}  // namespace psmnet::ocl

namespace psmnet {

PeakReport measure_peak(const std::string& device) {
  ocl::Runtime rt(device, /*profiling=*/true);
  ocl::PeakMeasurement m = ocl::measure_fma_peak(rt);
  return PeakReport{rt.info().name, m.gflops, m.seconds};
}

}  // namespace psmnet
