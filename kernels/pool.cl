// AvgPool2d with kernel = stride = POOL_K (the argument k), no padding, floor mode: output cell (oy, ox) is the
// mean of input rows oy*K..oy*K+K-1 and columns ox*K..ox*K+K-1; edge cells that would not fill a window are
// never produced (the host sizes the output as floor(H/K) x floor(W/K)). One work-item per output element.
// Each window row is summed in a vector register, row sums are added in order, and the total is divided by
// K*K like PyTorch's cpu avg_pool2d (count_include_pad is moot without padding). The summation order differs
// from PyTorch's strictly sequential one, so results agree to float round-off, not bitwise.
// The window is the argument k (POOL_K below), not a build option: PSMNet's four SPP windows were four
// programs, and on PoCL each costs a compile on a first run. Every window that is a multiple of 4 (all
// of PSMNet's) sums its rows in float4 vectors.
#include "common.cl"

#define POOL_K k

// in: C x in_h x in_w (dense, from element in_off); out: C x out_h x out_w with out_h = in_h / K, out_w = in_w / K.
// global = (out_w, out_h, C).
__kernel void avg_pool2d(__global const float* in, int in_off, int in_h, int in_w,
                         __global float* out, int out_off, int out_h, int out_w, int k) {
  const int ox = get_global_id(0), oy = get_global_id(1), c = get_global_id(2);
  if (ox >= out_w || oy >= out_h) return;
  const __global float* win = in + in_off + ((c * in_h + oy * POOL_K) * in_w + ox * POOL_K);
  float sum = 0.0f;
  for (int r = 0; r < POOL_K; ++r) {
    const __global float* row = win + r * in_w;
    if (POOL_K % 4 == 0) {
      float4 acc = vload4(0, row);
      for (int i = 1; i < POOL_K / 4; ++i) acc += vload4(i, row);
      sum += (acc.s0 + acc.s1) + (acc.s2 + acc.s3);
    } else {
      float rs = 0.0f;
      for (int i = 0; i < POOL_K; ++i) rs += row[i];
      sum += rs;
    }
  }
  out[out_off + (c * out_h + oy) * out_w + ox] = sum / (float)(POOL_K * POOL_K);
}
