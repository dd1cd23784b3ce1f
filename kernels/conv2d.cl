// 2D convolution (NCHW, N = 1), PyTorch semantics: zero padding, cross-correlation.
//   out = act(conv(in) + bias [+ residual]),  act = ReLU (after the residual add) when relu != 0.
//
// Register tiling: one work-item computes CO_TILE output channels x PX_TILE consecutive output pixels of
// one output row. The channels live in NVEC vectors of VW <= 16 lanes (CO_TILE 32 = two float16), so
// every multiply-add is a vector FMA of one broadcast input value times the weights of one
// (ci, ky, kx); PoCL's CPU device turns these straight into AVX-512 FMAs (it does not vectorise across
// work-items reliably).
//
// Weights are re-laid out by the host as [co_block][ci][ky][kx][CO_TILE] (output channels padded with
// zeros up to a multiple of CO_TILE), so each (ci, ky, kx) step is NVEC aligned vector loads and a
// work-item streams its weights contiguously. Bias is padded the same way: [co_block][CO_TILE].
//
// Build options (-D): CO_TILE (1, 2, 4, 8, 16 or 32), PX_TILE (>= 1), KSIZE (kernel size), DIL, and STRIDE
// for KSIZE 3. KSIZE/STRIDE/DIL are compile-time so the unrolled tap offsets fold into addressing
// immediates: a run-time stride made the 3x3 stride-1 layers ~1.7x slower. Without -DSTRIDE (the 1x1
// convs, a small share of the time) the stride is the argument `stride`: one program for both strides,
// one PoCL work-group function (~0.7 s) less to compile on a first run.
// NDRange: (ceil(Wo / PX_TILE), Ho, ceil(cout / CO_TILE)), rounded up to the work-group size; the extra
// work-items exit at once. All index arithmetic is int; the host checks every tensor fits in int range.
#include "common.cl"

#ifndef CO_TILE
#define CO_TILE 32
#endif
#ifndef PX_TILE
#define PX_TILE 8
#endif
#ifndef KSIZE
#define KSIZE 3
#endif
#ifndef STRIDE
#define STRIDE stride
#endif
#ifndef DIL
#define DIL 1
#endif

#define KK (KSIZE * KSIZE)

// CO_TILE channels = NVEC vectors of VW lanes (VW <= 16: AVX-512 holds 16 floats).
#if CO_TILE > 16
#define VW 16
#else
#define VW CO_TILE
#endif
#define NVEC (CO_TILE / VW)

#if VW == 1
typedef float vec_t;
#define VSTORE(v, p) (*(p) = (v))
#else
typedef CAT(float, VW) vec_t;
#define VSTORE(v, p) CAT(vstore, VW)((v), 0, (p))
#endif

// One kernel row ky of the current ci: load its KSIZE x NVEC weight vectors, then for each pixel p run
// over the taps kx. This order keeps few values live (PX_TILE x NVEC accumulators, the row's weights and
// a sliding window of inputs).
#define ROW(LOAD_X)                                                                               \
  {                                                                                               \
    vec_t wv[KSIZE][NVEC];                                                                        \
    _Pragma("unroll") for (int kx = 0; kx < KSIZE; ++kx)                                          \
      _Pragma("unroll") for (int v = 0; v < NVEC; ++v) wv[kx][v] = wp[(ky * KSIZE + kx) * NVEC + v]; \
    _Pragma("unroll") for (int p = 0; p < PX_TILE; ++p)                                           \
      _Pragma("unroll") for (int kx = 0; kx < KSIZE; ++kx) {                                      \
        const float x = LOAD_X;                                                                   \
        _Pragma("unroll") for (int v = 0; v < NVEC; ++v) acc[v][p] = fma((vec_t)(x), wv[kx][v], acc[v][p]); \
      }                                                                                           \
  }

__kernel void conv2d(__global const float* restrict in, int in_off,
                     __global const vec_t* restrict wt,    // [co_blocks][cin][KSIZE][KSIZE][NVEC] vectors
                     __global const vec_t* restrict bias,  // [co_blocks][NVEC] vectors
                     __global float* out, int out_off,               // may be res (in-place add)
                     __global const float* res, int res_off, int has_res,
                     int cin, int cout, int H, int W, int Ho, int Wo, int pad, int relu, int stride) {
  const int tx = get_global_id(0);
  const int oy = get_global_id(1);
  const int cob = get_global_id(2);
  const int ox0 = tx * PX_TILE;
  if (ox0 >= Wo || oy >= Ho || cob * CO_TILE >= cout) return;

  const int iy0 = oy * STRIDE - pad;
  const int ix0 = ox0 * STRIDE - pad;
  const int HW = H * W;
  const __global float* ip = in + in_off;
  const __global vec_t* wp = wt + cob * cin * KK * NVEC;

  vec_t acc[NVEC][PX_TILE];
#pragma unroll
  for (int v = 0; v < NVEC; ++v)
#pragma unroll
    for (int p = 0; p < PX_TILE; ++p) acc[v][p] = (vec_t)(0.0f);

  // Rows ky in [ky_lo, ky_hi) are inside the input; the others are zero padding and are skipped by a
  // uniform test. Tiles whose every column tap lies inside the input (almost all of them) need no
  // further checks; pixels past Wo in a partial last tile are computed from valid memory when in range
  // and then dropped.
  int ky_lo = 0, ky_hi = KSIZE;
  while (ky_lo < KSIZE && iy0 + ky_lo * DIL < 0) ++ky_lo;
  while (ky_hi > ky_lo && iy0 + (ky_hi - 1) * DIL >= H) --ky_hi;
  const bool cols_inside = ix0 >= 0 && ix0 + (PX_TILE - 1) * STRIDE + (KSIZE - 1) * DIL < W;
  if (cols_inside) {
    for (int ci = 0; ci < cin; ++ci) {
#pragma unroll
      for (int ky = 0; ky < KSIZE; ++ky) {
        if (ky >= ky_lo && ky < ky_hi) {
          const __global float* row = ip + (iy0 + ky * DIL) * W + ix0;
          ROW(row[kx * DIL + p * STRIDE])
        }
      }
      ip += HW;
      wp += KK * NVEC;
    }
  } else {
    // Left/right border tiles: columns outside the input read a clamped in-range address and are masked
    // to zero (zero padding).
    for (int ci = 0; ci < cin; ++ci) {
#pragma unroll
      for (int ky = 0; ky < KSIZE; ++ky) {
        if (ky >= ky_lo && ky < ky_hi) {
          const __global float* row = ip + (iy0 + ky * DIL) * W;
          ROW((ix0 + kx * DIL + p * STRIDE >= 0 && ix0 + kx * DIL + p * STRIDE < W)
                  ? row[clamp(ix0 + kx * DIL + p * STRIDE, 0, W - 1)] : 0.0f)
        }
      }
      ip += HW;
      wp += KK * NVEC;
    }
  }

  // Epilogue: bias, optional residual, optional ReLU; write the CO_TILE x PX_TILE tile to NCHW. The
  // tile is transposed through private memory so that each output channel's PX_TILE pixels go out as one
  // vector store: the CO_TILE channel rows are H*W floats apart, and for power-of-two maps they all hit
  // the same cache set, where 128 scalar stores stall on the line fills far longer than 16 vector stores.
  const int HWo = Ho * Wo;
  const int co0 = cob * CO_TILE;
  const int nco = min(CO_TILE, cout - co0);
  const int base = co0 * HWo + oy * Wo + ox0;
  float tile[CO_TILE][PX_TILE];
#pragma unroll
  for (int p = 0; p < PX_TILE; ++p) {
    float tmp[CO_TILE];
#pragma unroll
    for (int v = 0; v < NVEC; ++v) VSTORE(acc[v][p] + bias[cob * NVEC + v], tmp + v * VW);
#pragma unroll
    for (int c = 0; c < CO_TILE; ++c) tile[c][p] = tmp[c];
  }
#if PX_TILE == 2 || PX_TILE == 4 || PX_TILE == 8 || PX_TILE == 16
  if (ox0 + PX_TILE <= Wo) {
    typedef CAT(float, PX_TILE) pxvec_t;
    for (int c = 0; c < nco; ++c) {
      const int idx = base + c * HWo;
      pxvec_t r = CAT(vload, PX_TILE)(0, tile[c]);
      if (has_res) r += CAT(vload, PX_TILE)(0, res + res_off + idx);
      if (relu) r = select(r, (pxvec_t)(0.0f), r < (pxvec_t)(0.0f));  // keeps NaN, like torch.relu
      CAT(vstore, PX_TILE)(r, 0, out + out_off + idx);
    }
    return;
  }
#endif
  for (int c = 0; c < nco; ++c) {
    for (int p = 0; p < PX_TILE; ++p) {
      if (ox0 + p < Wo) {
        const int idx = base + c * HWo + p;
        float r = tile[c][p];
        if (has_res) r += res[res_off + idx];
        if (relu) r = r < 0.0f ? 0.0f : r;  // keeps NaN, like torch.relu
        out[out_off + idx] = r;
      }
    }
  }
}
