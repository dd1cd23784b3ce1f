// The device's FMA peak, measured by kernels/peak.cl: what benchmarks quote "% of peak" against.
#pragma once
#include "cl/runtime.hpp"

namespace psmnet::ocl {

struct PeakMeasurement {
  double gflops = 0;   // best launch
  double seconds = 0;  // device time of the best launch
  double flops = 0;    // FLOPs of one launch (FMA = 2)
};

// Needs a profiling runtime (device time from events). Sizes the launch to ~50 ms, best of `launches`.
PeakMeasurement measure_fma_peak(Runtime& rt, int launches = 5);

}  // namespace psmnet::ocl
