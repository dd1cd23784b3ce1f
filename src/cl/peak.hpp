// The device's FMA peak, measured by kernels/peak.cl: what benchmarks quote "% of peak" against.
#pragma once
#include <vector>

#include "cl/runtime.hpp"

namespace psmnet::ocl {

struct PeakMeasurement {
  double gflops = 0;   // best launch
  double seconds = 0;  // device time of the best launch
  double flops = 0;    // FLOPs of one launch (FMA = 2)
};

// The launch the probe uses on a device: global work-items and work-group size (0 = the runtime's choice),
// right for the device type and the runtime.
struct PeakShape {
  std::size_t global = 0, local = 0;
};
PeakShape peak_shape(const DeviceInfo& info);
// The chain counts (NACC) the probe tries on a device, from its native float vector width; the best counts.
std::vector<int> peak_chains(const DeviceInfo& info);

// kernels/peak.cl launched as global x local (local 0 = cl::NullRange). Needs a profiling runtime (device
// time from events). Sizes the launch to ~50 ms, best of `launches`.
PeakMeasurement measure_fma(Runtime& rt, std::size_t global, std::size_t local, int chains, int launches = 5);
// measure_fma with peak_shape(rt.info()), the best of peak_chains(rt.info()): what `devices --peak` and bench quote.
PeakMeasurement measure_fma_peak(Runtime& rt, int launches = 5);

}  // namespace psmnet::ocl
