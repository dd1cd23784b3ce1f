// Timing helper of the kernel benchmarks (kernel_bench.cpp): device time from profiling events. The test
// machine is shared, so each timed run also records how busy the CPUs were with OTHER processes
// (from /proc/stat minus this process's own CPU time); runs disturbed by others are retried.
#pragma once
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "cl/runtime.hpp"

namespace psmnet::test {

struct CpuClock {
  double busy = 0, total = 0, own = 0;  // seconds: all CPUs busy, all CPUs total, this process
  static CpuClock now() {
    CpuClock c;
    std::ifstream f("/proc/stat");
    std::string cpu;
    double v[10] = {};
    f >> cpu;
    for (double& x : v) f >> x;
    const double hz = 100.0;  // USER_HZ
    c.total = (v[0] + v[1] + v[2] + v[3] + v[4] + v[5] + v[6] + v[7]) / hz;
    c.busy = c.total - (v[3] + v[4]) / hz;
    rusage u{};
    getrusage(RUSAGE_SELF, &u);
    c.own = double(u.ru_utime.tv_sec + u.ru_stime.tv_sec) + 1e-6 * double(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
    return c;
  }
};

struct Timing {
  double ms = 0;           // best (least disturbed, then fastest) device time of the kernels, ms
  double others_busy = 0;  // fraction of all CPUs that other processes used during that run
};

// The device time of one run after a warm-up run, in ms (no waiting for a quiet host: for sweeps whose
// rounds interleave, so that a busy host slows every candidate alike).
template <typename F>
double once_device_ms(ocl::Runtime& rt, F enqueue) {
  enqueue();
  rt.finish();
  rt.take_profile();
  enqueue();
  rt.finish();
  double t = 0;
  for (auto& p : rt.take_profile())
    t += double(p.event.getProfilingInfo<CL_PROFILING_COMMAND_END>() -
                p.event.getProfilingInfo<CL_PROFILING_COMMAND_START>()) * 1e-6;
  return t;
}

// Runs `enqueue` once to warm up (kernel builds), then `reps` timed runs, retrying (after a pause) runs
// during which other processes kept more than 10% of the CPUs busy, up to 20 * reps tries. Returns the
// fastest undisturbed run, or the fastest run when none was undisturbed. rt must be a profiling runtime.
template <typename F>
Timing best_device_ms(ocl::Runtime& rt, int reps, F enqueue) {
  enqueue();
  rt.finish();
  rt.take_profile();
  Timing best{1e300, 1}, best_any{1e300, 1};
  int good = 0;
  for (int tries = 0; tries < 20 * reps && good < reps; ++tries) {
    const CpuClock c0 = CpuClock::now();
    enqueue();
    rt.finish();
    const CpuClock c1 = CpuClock::now();
    double t = 0;
    for (auto& p : rt.take_profile())
      t += double(p.event.getProfilingInfo<CL_PROFILING_COMMAND_END>() -
                  p.event.getProfilingInfo<CL_PROFILING_COMMAND_START>()) * 1e-6;
    const double span = c1.total - c0.total;
    const double others = span > 0 ? std::max(0.0, (c1.busy - c0.busy) - (c1.own - c0.own)) / span : 0.0;
    if (t < best_any.ms) best_any = {t, others};
    if (others <= 0.10) {
      ++good;
      if (t < best.ms) best = {t, others};
    } else {
      std::this_thread::sleep_for(std::chrono::milliseconds(500));
    }
  }
  return good > 0 ? best : best_any;
}

}  // namespace psmnet::test
