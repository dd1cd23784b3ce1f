// AvgPool2d with kernel = stride = POOL_K (a -D option), no padding, floor mode: output cell (oy, ox) is the
// mean of input rows oy*K..oy*K+K-1 and columns ox*K..ox*K+K-1; edge cells that would not fill a window are
// never produced (the host sizes the output as floor(H/K) x floor(W/K)). One work-item per output element.
// Each window row is summed in a vector register, row sums are added in order, and the total is divided by
// K*K like PyTorch's cpu avg_pool2d (count_include_pad is moot without padding). The summation order differs
// from PyTorch's strictly sequential one, so results agree to float round-off, not bitwise.
#ifndef POOL_K
#error "build pool.cl with -DPOOL_K=<window size>"
#endif

#if POOL_K % 16 == 0
#define VEC 16
#define VTYPE float16
#define VLOAD vload16
#define HSUM(v) (((v).s0 + (v).s1 + (v).s2 + (v).s3) + ((v).s4 + (v).s5 + (v).s6 + (v).s7) + \
                 ((v).s8 + (v).s9 + (v).sa + (v).sb) + ((v).sc + (v).sd + (v).se + (v).sf))
#elif POOL_K % 8 == 0
#define VEC 8
#define VTYPE float8
#define VLOAD vload8
#define HSUM(v) (((v).s0 + (v).s1 + (v).s2 + (v).s3) + ((v).s4 + (v).s5 + (v).s6 + (v).s7))
#elif POOL_K % 4 == 0
#define VEC 4
#define VTYPE float4
#define VLOAD vload4
#define HSUM(v) (((v).s0 + (v).s1) + ((v).s2 + (v).s3))
#else
#define VEC 1
#endif

// in: C x in_h x in_w (dense, from element in_off); out: C x out_h x out_w with out_h = in_h / K, out_w = in_w / K.
// global = (out_w, out_h, C).
__kernel void avg_pool2d(__global const float* in, int in_off, int in_h, int in_w,
                         __global float* out, int out_off, int out_h, int out_w) {
  const int ox = get_global_id(0), oy = get_global_id(1), c = get_global_id(2);
  if (ox >= out_w || oy >= out_h) return;
  const __global float* win = in + in_off + ((c * in_h + oy * POOL_K) * in_w + ox * POOL_K);
  float sum = 0.0f;
  for (int r = 0; r < POOL_K; ++r) {
    const __global float* row = win + r * in_w;
#if VEC > 1
    VTYPE acc = VLOAD(0, row);
#pragma unroll
    for (int i = 1; i < POOL_K / VEC; ++i) acc += VLOAD(i, row);
    sum += HSUM(acc);
#else
    float rs = 0.0f;
    for (int i = 0; i < POOL_K; ++i) rs += row[i];
    sum += rs;
#endif
  }
  out[out_off + (c * out_h + oy) * out_w + ox] = sum / (float)(POOL_K * POOL_K);
}
