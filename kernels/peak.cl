// FMA throughput probe (psmnet-cl devices --peak): each work-item runs NACC independent float16 FMA
// chains for `iters` rounds, enough independent chains to cover the FMA latency of every pipe. The
// values stay finite (a < 1) and the sum is stored so the compiler cannot drop the loop.
#include "common.cl"

#ifndef NACC
#define NACC 8
#endif

__kernel void fma_peak(__global float* out, int iters, float a, float b) {
  const float base = (float)get_global_id(0) * 1e-3f;
  float16 acc[NACC];
#pragma unroll
  for (int k = 0; k < NACC; ++k) acc[k] = (float16)(base + (float)k);
  for (int i = 0; i < iters; ++i) {
#pragma unroll
    for (int k = 0; k < NACC; ++k) acc[k] = fma(acc[k], (float16)(a), (float16)(b));
  }
  float16 s = acc[0];
#pragma unroll
  for (int k = 1; k < NACC; ++k) s += acc[k];
  out[get_global_id(0)] = s.s0 + s.s1 + s.s2 + s.s3 + s.s4 + s.s5 + s.s6 + s.s7 + s.s8 + s.s9 + s.sa + s.sb +
                          s.sc + s.sd + s.se + s.sf;
}
