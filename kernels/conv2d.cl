// 2D convolution (NCHW, N = 1), PyTorch semantics: zero padding, cross-correlation.
//   out = act(conv(in) + bias [+ residual]),  act = ReLU (after the residual add) when relu != 0.
//
// Register tiling: one work-item computes CO_TILE output channels x PX_TILE consecutive output pixels of
// one output row. The CO_TILE channels live in one vector (float16 by default), so every multiply-add is
// a vector FMA of one broadcast input value times the CO_TILE weights of one (ci, ky, kx); PoCL's CPU
// device turns these straight into AVX-512 FMAs (it does not vectorise across work-items reliably).
//
// Weights are re-laid out by the host as [co_block][ci][ky][kx][CO_TILE] (output channels padded with
// zeros up to a multiple of CO_TILE), so each (ci, ky, kx) step is one aligned vector load and a
// work-item streams its weights contiguously. Bias is padded the same way: [co_block][CO_TILE].
//
// Build options (-D): CO_TILE (1, 2, 4, 8 or 16), PX_TILE (>= 1), KSIZE (kernel size), STRIDE, DIL.
// KSIZE/STRIDE/DIL are compile-time so the unrolled tap offsets fold into addressing immediates.
// NDRange: (ceil(Wo / PX_TILE), Ho, ceil(cout / CO_TILE)); extra work-items (rounded-up global sizes) exit.
// All index arithmetic is int; the host checks every tensor fits in an int element range.

#ifndef CO_TILE
#define CO_TILE 16
#endif
#ifndef PX_TILE
#define PX_TILE 8
#endif
#ifndef KSIZE
#define KSIZE 3
#endif
#ifndef STRIDE
#define STRIDE 1
#endif
#ifndef DIL
#define DIL 1
#endif

#define KK (KSIZE * KSIZE)
#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)

#if CO_TILE == 1
typedef float vec_t;
#define VSTORE(v, p) (*(p) = (v))
#else
typedef CAT(float, CO_TILE) vec_t;
#define VSTORE(v, p) CAT(vstore, CO_TILE)((v), 0, (p))
#endif

__kernel void conv2d(__global const float* restrict in, int in_off,
                     __global const vec_t* restrict wt,    // [co_blocks][cin][KSIZE][KSIZE] vectors
                     __global const vec_t* restrict bias,  // [co_blocks] vectors
                     __global float* restrict out, int out_off,
                     __global const float* restrict res, int res_off, int has_res,
                     int cin, int cout, int H, int W, int Ho, int Wo, int pad, int relu) {
  const int tx = get_global_id(0);
  const int oy = get_global_id(1);
  const int cob = get_global_id(2);
  const int ox0 = tx * PX_TILE;
  if (ox0 >= Wo || oy >= Ho || cob * CO_TILE >= cout) return;

  const int iy0 = oy * STRIDE - pad;
  const int ix0 = ox0 * STRIDE - pad;
  const int HW = H * W;
  const __global float* ip = in + in_off;
  const __global vec_t* wp = wt + cob * cin * KK;

  vec_t acc[PX_TILE];
#pragma unroll
  for (int p = 0; p < PX_TILE; ++p) acc[p] = (vec_t)(0.0f);

  // Interior tiles (every tap of every pixel of the tile inside the input) take the unchecked loop.
  // Pixels past Wo in a partial last tile are computed from valid memory when in range and then dropped.
  const bool interior = iy0 >= 0 && iy0 + (KSIZE - 1) * DIL < H && ix0 >= 0 &&
                        ix0 + (PX_TILE - 1) * STRIDE + (KSIZE - 1) * DIL < W;
  if (interior) {
    ip += iy0 * W + ix0;
    for (int ci = 0; ci < cin; ++ci) {
#pragma unroll
      for (int ky = 0; ky < KSIZE; ++ky) {
        const __global float* row = ip + ky * DIL * W;
#pragma unroll
        for (int kx = 0; kx < KSIZE; ++kx) {
          const vec_t wv = wp[ky * KSIZE + kx];
#pragma unroll
          for (int p = 0; p < PX_TILE; ++p) acc[p] = fma((vec_t)(row[kx * DIL + p * STRIDE]), wv, acc[p]);
        }
      }
      ip += HW;
      wp += KK;
    }
  } else {
    // Border tiles: rows outside the input are skipped (zero padding contributes nothing); columns
    // outside read a clamped in-range address and are masked to zero.
    for (int ci = 0; ci < cin; ++ci) {
#pragma unroll
      for (int ky = 0; ky < KSIZE; ++ky) {
        const int iy = iy0 + ky * DIL;
        if (iy < 0 || iy >= H) continue;
        const __global float* row = ip + iy * W;
#pragma unroll
        for (int kx = 0; kx < KSIZE; ++kx) {
          const vec_t wv = wp[ky * KSIZE + kx];
#pragma unroll
          for (int p = 0; p < PX_TILE; ++p) {
            const int ix = ix0 + kx * DIL + p * STRIDE;
            const float v = row[clamp(ix, 0, W - 1)];
            acc[p] = fma((vec_t)((ix >= 0 && ix < W) ? v : 0.0f), wv, acc[p]);
          }
        }
      }
      ip += HW;
      wp += KK;
    }
  }

  // Epilogue: bias, optional residual, optional ReLU; scatter the CO_TILE x PX_TILE tile to NCHW.
  const int HWo = Ho * Wo;
  const vec_t b = bias[cob];
  const int co0 = cob * CO_TILE;
  const int nco = min(CO_TILE, cout - co0);
  const int base = co0 * HWo + oy * Wo + ox0;
  float tmp[CO_TILE];
#pragma unroll
  for (int p = 0; p < PX_TILE; ++p) {
    if (ox0 + p < Wo) {  // no early exit: the loop must unroll so acc[] stays in registers
      VSTORE(acc[p] + b, tmp);
      for (int c = 0; c < nco; ++c) {
        const int idx = base + c * HWo + p;
        float r = tmp[c];
        if (has_res) r += res[res_off + idx];
        if (relu) r = r < 0.0f ? 0.0f : r;  // keeps NaN, like torch.relu
        out[out_off + idx] = r;
      }
    }
  }
}
