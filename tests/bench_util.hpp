// Timing helper for the hidden [bench] test cases: device time from profiling events.
#pragma once
#include <algorithm>
#include <vector>

#include "cl/runtime.hpp"

namespace psmnet::test {

// Median over `reps` runs of the summed device time (ms) of the kernels `enqueue` issues, after one
// warm-up run (which also builds the kernels). rt must be a profiling runtime.
template <typename F>
double median_device_ms(ocl::Runtime& rt, int reps, F enqueue) {
  enqueue();
  rt.finish();
  rt.take_profile();
  std::vector<double> ms;
  for (int r = 0; r < reps; ++r) {
    enqueue();
    rt.finish();
    double t = 0;
    for (auto& p : rt.take_profile())
      t += double(p.event.getProfilingInfo<CL_PROFILING_COMMAND_END>() -
                  p.event.getProfilingInfo<CL_PROFILING_COMMAND_START>()) * 1e-6;
    ms.push_back(t);
  }
  std::sort(ms.begin(), ms.end());
  return ms[ms.size() / 2];
}

}  // namespace psmnet::test
