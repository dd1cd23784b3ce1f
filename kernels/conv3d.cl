// 3x3x3 convolution, padding 1, dilation 1, stride STRIDE, with a fused epilogue
//   out = act(conv(in) + bias [+ residual])   (ReLU after the residual add)
// Tensors are dense C x D x H x W float32; every pointer comes with an element offset.
//
// Tiling: one work-item computes NV vectors of TCO output channels (lane = output channel; GCO = NV * TCO
// channels in all) x TW output voxels along W. Weights are re-laid out by the host as
//   [cout / GCO][kz][ky][cin][kx][GCO]   (zero-padded to a multiple of GCO)
// so one vector load gives TCO output channels' weights for one (ci, tap) and the hot loop, over input
// channels for one (kz, ky) row of taps, walks them contiguously. The input value is broadcast. On PoCL's
// CPU device the vector lanes are the SIMD lanes; no local memory, no barriers. The z/y padding is
// handled by clipping the tap ranges, the x padding by a checked row load only at the row ends.
//
// NDRange: global = (ceil(OW / TW), OH, OD * ceil(cout / GCO)), any local size;
// gid2 = oz * ceil(cout / GCO) + cog: the channel groups of one plane run one after another, so the input
// planes they share are still in cache (cog outermost re-read the whole input from memory per group: the
// stride-2 32 -> 64 convs' input is 50 MB at 256x512). Work-items beyond the tensor compute nothing.
//
// CCH < 64: input channels go in chunks of CCH with the work-group in step (a barrier after each chunk):
// one chunk's weights, 27 * CCH * GCO floats, come from memory for the first work-item and from L1 for the
// rest. Each work-item streaming all cin * 27 * GCO of them, beyond L1, was L2 traffic of 1 byte per FLOP
// with 2 voxels per work-item, about the L2's bandwidth at the FMA peak. CCH = 64: 64 channels a pass (all
// of a PSMNet layer's) and no barrier (a single chunk with its barrier ran the stride-1 convs 15% slower on
// PoCL). Not the cost-volume form, whose channel loop is split at the left/right boundary.
//
// COST_VOLUME: the input is PSMNet's cost volume, never materialised. With C = cin / 2:
//   cost[ci][d][y][x] = x >= d ? left[ci][y][x] : 0            for ci <  C
//   cost[ci][d][y][x] = x >= d ? right[ci - C][y][x - d] : 0   for ci >= C
// where `in` holds left (C x H x W), `in2` holds right, and ID is the number of disparities.
//
// Options (-D, all always given by the host, see ops::Conv3d::schema): TCO in {1, 2, 4, 8, 16}, NV >= 1,
// TW >= 1, CCH in 1..64, STRIDE in {1, 2}, COST_VOLUME, XVEC; TH and TZ for conv3d_xvec.
// XVEC=1 builds the conv3d_xvec kernel below instead (each build holds one kernel: building both made
// every PoCL build ~40% slower).
#include "common.cl"

#define GCO (NV * TCO)

#include "channel_vector.cl"

// RELU and RESIDUAL are the kernel arguments relu and residual (0/1), not build options: each combination
// was a program of its own, and on PoCL every program costs a compile of ~1 s on a first run, for a
// branch that is uniform over the launch and only in the epilogue.
#define RELU relu
#define RESIDUAL residual

#if !XVEC

// Input values along x needed by TW outputs: x = ox0 * STRIDE - 1 ... (ox0 + TW - 1) * STRIDE + 1.
#define NIN ((TW - 1) * STRIDE + 3)

// For input channels ci = 0 .. n-1 with rows at src + ci * cstride (x = ix0 + j at src[ix0 + j]) and
// weights at w + ci * 3 * GCO: acc += the row's three kx taps. CHECKED loads zero outside [lo, IW).
#define ROW_LOOP(CHECKED)                                                                \
  for (int ci = 0; ci < n; ++ci) {                                                       \
    __global const storage_t* s = src + ci * cstride + ix0;                              \
    prefetch_bytes(s + IW, NIN * (int)sizeof(storage_t));                                \
    float row[NIN];                                                                      \
    _Pragma("unroll") for (int j = 0; j < NIN; ++j) row[j] =                             \
        (!(CHECKED) || (ix0 + j >= lo && ix0 + j < IW)) ? SLOAD(j, s) : 0.0f;            \
    _Pragma("unroll") for (int kx = 0; kx < 3; ++kx) {                                   \
      _Pragma("unroll") for (int v = 0; v < NV; ++v) {                                   \
        const vec_t wv = VLOAD(kx * NV + v, w);                                          \
        _Pragma("unroll") for (int t = 0; t < TW; ++t) acc[v][t] =                       \
            fma(wv, (vec_t)(row[t * STRIDE + kx]), acc[v][t]);                           \
      }                                                                                  \
    }                                                                                    \
    w += 3 * GCO;                                                                        \
  }

// Each channel's next row (the next ky's, IW further) is prefetched (prefetch_bytes): the channels are
// streams of their own, which the hardware prefetchers miss. The stride-2 32 -> 64 convs took 0.64x the
// time with it in kernel_bench and ~0.83x in the network at 256x512 (prefetching 4 channels ahead instead
// gained nothing in the network). After the last ky the hint is a row no one reads, harmlessly.
// All input channels of one source for one (kz, ky): the unchecked loop when the whole row segment is
// inside [lo, IW), nothing when it is all below lo (cost volume: x < d), else the checked loop.
#define ROWS(SRC, CSTRIDE, N, W, LO)                         \
  {                                                          \
    __global const storage_t* src = (SRC);                   \
    const int cstride = (CSTRIDE), n = (N), lo = (LO);       \
    __global const float* w = (W);                           \
    if (ix0 >= lo && ix0 + NIN <= IW) {                      \
      ROW_LOOP(0)                                            \
    } else if (ix0 + NIN > lo) {                             \
      ROW_LOOP(1)                                            \
    }                                                        \
  }

__kernel void conv3d(__global const storage_t* restrict in, int in_off,
                     __global const storage_t* restrict in2, int in2_off,
                     __global const float* restrict wt, __global const float* restrict bias,
                     __global const out_storage_t* res, int res_off,
                     __global out_storage_t* out, int out_off,
                     int cin, int cout, int ID, int IH, int IW, int OD, int OH, int OW, int relu,
                     int residual) {
  const int ox0 = (int)get_global_id(0) * TW;
  const int oy = (int)get_global_id(1);
  const int g2 = (int)get_global_id(2);
  const int ncog = (cout + GCO - 1) / GCO;
  const int oz = g2 / ncog;
  const int cog = g2 - oz * ncog;
  const int active = ox0 < OW && oy < OH && oz < OD;
#if !(CCH < 64 && !COST_VOLUME)
  if (!active) return;  // else every work-item reaches the barriers below; those beyond compute nothing
#endif

  vec_t acc[NV][TW];
#pragma unroll
  for (int v = 0; v < NV; ++v) {
    const vec_t b = VLOAD(cog * NV + v, bias);
#pragma unroll
    for (int t = 0; t < TW; ++t) acc[v][t] = b;
  }

  const int iz0 = oz * STRIDE - 1;
  const int iy0 = oy * STRIDE - 1;
  const int ix0 = ox0 * STRIDE - 1;
  // Taps whose input plane/row lies inside the volume.
  const int kz0 = max(0, -iz0), kz1 = min(3, ID - iz0);
  const int ky0 = max(0, -iy0), ky1 = min(3, IH - iy0);
  const int plane = IH * IW;

#if COST_VOLUME
  for (int kz = kz0; kz < kz1; ++kz) {
    const int iz = iz0 + kz;
    for (int ky = ky0; ky < ky1; ++ky) {
      const int iy = iy0 + ky;
      __global const float* wk = wt + (cog * 9 + kz * 3 + ky) * cin * (3 * GCO);
      // Disparity iz: left is visible at x >= iz, right is read shifted by iz.
      const int C = cin / 2;
      ROWS(in + in_off + iy * IW, plane, C, wk, iz)
      ROWS(in2 + in2_off + iy * IW - iz, plane, C, wk + C * (3 * GCO), iz)
    }
  }
#else
  // CCH input channels at a time, the work-group in step below 64 (see the top).
  for (int c0 = 0; c0 < cin; c0 += CCH) {
    if (active) {
      const int nch = min(CCH, cin - c0);
      for (int kz = kz0; kz < kz1; ++kz) {
        const int iz = iz0 + kz;
        for (int ky = ky0; ky < ky1; ++ky) {
          const int iy = iy0 + ky;
          __global const float* wk = wt + ((cog * 9 + kz * 3 + ky) * cin + c0) * (3 * GCO);
          ROWS(in + in_off + (c0 * ID + iz) * plane + iy * IW, ID * plane, nch, wk, 0)
        }
      }
    }
#if CCH < 64
    barrier(CLK_GLOBAL_MEM_FENCE);
#endif
  }
  if (!active) return;
#endif

  // Epilogue: lane l of vector u is output channel co = cog * GCO + u * TCO + l, voxel ox0 + t.
  // The tile goes through private memory so that each channel's voxels are stored consecutively:
  // storing lane by lane (channels interleaved) measured 20% slower here, 1.7x slower in deconv3d.cl.
  const int ovol = OD * OH * OW;
  const int obase = (cog * GCO) * ovol + (oz * OH + oy) * OW + ox0;
  const int nco = min(GCO, cout - cog * GCO);
  const int nt = min(TW, OW - ox0);
  float tile[TW][GCO];
#pragma unroll
  for (int t = 0; t < TW; ++t)
#pragma unroll
    for (int u = 0; u < NV; ++u) VSTORE(acc[u][t], u, tile[t]);
  if (nt == TW) {
    for (int l = 0; l < nco; ++l) STORE_CHANNEL(TW)
  } else {
    for (int l = 0; l < nco; ++l) STORE_CHANNEL(nt)
  }
}

#else  // XVEC

// ---------------------------------------------------------------------------------------------------
// conv3d_xvec: the same convolution for stride 1 and few output channels (PSMNet's 32 -> 1 heads), where
// a vector over output channels would be mostly padding. Here the vector runs along W instead: one
// work-item computes NV x 16 consecutive x (NV float16) x TH output rows x TCO output channels (separate
// accumulators, weights broadcast). Each input row segment is loaded once as three float16 per block
// shifted by -1, 0, +1 and feeds up to 3 of the TH output rows; each broadcast weight feeds NV FMAs.
// NDRange: global = (ceil(OW / (16 * NV)), ceil(OH / TH), ceil(OD / TZ) * ceil(cout / TCO)): each
// work-item walks TZ output planes. Same weight layout with GCO = TCO.
// Options: TCO (any >= 1), NV (1, 2), TH >= 1, TZ >= 1.

// XROW's mode 3, the rare narrow or ragged block: a function of its own, not inlined, so that its
// 16 * NV + 2 checked scalar loads are compiled once instead of in every copy of the row loop.
static __attribute__((noinline)) void xrow_checked(__global const storage_t* s, int ox0, int IW, float16* xl,
                                                   float16* xc, float16* xr) {
  float e[16 * NV + 2];
  for (int j = 0; j < 16 * NV + 2; ++j) {
    const int x = ox0 - 1 + j;
    e[j] = (x >= 0 && x < IW) ? SLOAD(x, s) : 0.0f;
  }
  for (int b = 0; b < NV; ++b) {
    xl[b] = vload16(0, e + 16 * b);
    xc[b] = vload16(0, e + 16 * b + 1);
    xr[b] = vload16(0, e + 16 * b + 2);
  }
}

// Loads the three shifted vectors xl[b][i] = x[x0 + i - 1], xc[b][i] = x[x0 + i], xr[b][i] = x[x0 + i + 1]
// of row s for each block b (x0 = ox0 + 16 * b; zero outside [0, IW)). MODE 0: interior; 1: ox0 == 0 (left
// edge); 2: ox0 + 16 * NV == IW (right edge); 3: anything else (a ragged right edge, W = 312 at 384x1248:
// masked vector loads where they stay inside the tensor [tlo, thi), else checked scalar loads; the scalar
// form alone made those work-items several times slower than the rest).
#define XROW(MODE)                                                                              \
  float16 xl[NV], xc[NV], xr[NV];                                                               \
  if ((MODE) == 3) {                                                                            \
    if (s + ox0 - 1 >= tlo && s + ox0 + 16 * NV + 1 <= thi) {                                   \
      _Pragma("unroll") for (int b = 0; b < NV; ++b) {                                          \
        const int x0 = ox0 + 16 * b;                                                            \
        xl[b] = sload16_masked(s + x0 - 1, x0 - 1, IW);                                         \
        xc[b] = sload16_masked(s + x0, x0, IW);                                                 \
        xr[b] = sload16_masked(s + x0 + 1, x0 + 1, IW);                                         \
      }                                                                                         \
    } else {                                                                                    \
      xrow_checked(s, ox0, IW, xl, xc, xr);                                                     \
    }                                                                                           \
  } else {                                                                                      \
    _Pragma("unroll") for (int b = 0; b < NV; ++b) {                                            \
      const int x0 = ox0 + 16 * b;                                                              \
      xc[b] = SLOADN(16, 0, s + x0);                                                            \
      if ((MODE) == 1 && b == 0) {                                                              \
        const float16 c = xc[0];                                                                \
        xl[0] = (float16)(0.0f, c.s0, c.s1, c.s2, c.s3, c.s4, c.s5, c.s6, c.s7, c.s8, c.s9, c.sa, \
                          c.sb, c.sc, c.sd, c.se);                                              \
      } else {                                                                                  \
        xl[b] = SLOADN(16, 0, s + x0 - 1);                                                      \
      }                                                                                         \
      if ((MODE) == 2 && b == NV - 1) {                                                         \
        const float16 c = xc[b];                                                                \
        xr[b] = (float16)(c.s1, c.s2, c.s3, c.s4, c.s5, c.s6, c.s7, c.s8, c.s9, c.sa, c.sb, c.sc, \
                          c.sd, c.se, c.sf, 0.0f);                                              \
      } else {                                                                                  \
        xr[b] = SLOADN(16, 0, s + x0 + 1);                                                      \
      }                                                                                         \
    }                                                                                           \
  }

// Each channel's next row (what the next r_in reads) is prefetched (prefetch_bytes): the channels are
// streams of their own, 1.5 MB apart at 256x512, which the hardware prefetchers miss (the heads took 0.85x
// the time with it, in the network at 256x512; prefetching 4 or 16 channels ahead instead was slower).
// After the last row the hint is a row no one reads, harmlessly.
// Over input channels for input row r_in (iy = oy0 - 1 + r_in) of plane kz: every output row r with
// ky = r_in - r in [0, 3) gets the row's three taps.
#define XROW_LOOP(MODE)                                                                         \
  for (int ci = 0; ci < cin; ++ci) {                                                            \
    __global const storage_t* s = src + ci * vol;                                               \
    prefetch_bytes(s + W + ox0 - 1, (16 * NV + 2) * (int)sizeof(storage_t));                     \
    XROW(MODE)                                                                                  \
    _Pragma("unroll") for (int r = 0; r < TH; ++r) {                                            \
      const int ky = r_in - r;                                                                  \
      if (ky >= 0 && ky < 3) {                                                                  \
        __global const float* w = wk + (ky * cin + ci) * (3 * TCO);                             \
        _Pragma("unroll") for (int g = 0; g < TCO; ++g) {                                       \
          const float16 w0 = (float16)(w[g]), w1 = (float16)(w[TCO + g]), w2 = (float16)(w[2 * TCO + g]); \
          _Pragma("unroll") for (int b = 0; b < NV; ++b) {                                      \
            acc[g][r][b] = fma(xl[b], w0, acc[g][r][b]);                                        \
            acc[g][r][b] = fma(xc[b], w1, acc[g][r][b]);                                        \
            acc[g][r][b] = fma(xr[b], w2, acc[g][r][b]);                                        \
          }                                                                                     \
        }                                                                                       \
      }                                                                                         \
    }                                                                                           \
  }

// Same arguments as conv3d (in2 is unused, the output dims equal the input dims).
__kernel void conv3d_xvec(__global const storage_t* restrict in, int in_off,
                          __global const storage_t* restrict in2, int in2_off,
                          __global const float* restrict wt, __global const float* restrict bias,
                          __global const out_storage_t* res, int res_off,
                          __global out_storage_t* out, int out_off,
                          int cin, int cout, int D, int H, int W, int OD, int OH, int OW, int relu,
                          int residual) {
  const int IW = W;
  const int ox0 = (int)get_global_id(0) * (16 * NV);
  const int oy0 = (int)get_global_id(1) * TH;
  const int g2 = (int)get_global_id(2);
  const int zchunks = (D + TZ - 1) / TZ;
  const int cog = g2 / zchunks;
  const int oz0 = (g2 - cog * zchunks) * TZ;
  if (ox0 >= W || oy0 >= H || cog * TCO >= cout) return;

  const int mode = ox0 + 16 * NV + 1 <= W ? (ox0 > 0 ? 0 : 1) : (ox0 + 16 * NV == W && ox0 > 0 ? 2 : 3);
  const int plane = H * W, vol = D * plane;
  __global const storage_t* tlo = in + in_off;  // the input tensor, for XROW's mode 3
  __global const storage_t* thi = tlo + cin * vol;
  // TZ consecutive output planes, one after the other: the input planes oz0 - 1 ... oz0 + TZ that they
  // share are read from memory once and then from cache (the 32 -> 1 heads are bound by memory traffic
  // when every plane is its own work-item).
  for (int oz = oz0; oz < min(oz0 + TZ, D); ++oz) {
  float16 acc[TCO][TH][NV];
#pragma unroll
  for (int g = 0; g < TCO; ++g) {
    const float bg = bias[cog * TCO + g];
#pragma unroll
    for (int r = 0; r < TH; ++r)
#pragma unroll
      for (int b = 0; b < NV; ++b) acc[g][r][b] = (float16)(bg);
  }

  const int kz0 = max(0, 1 - oz), kz1 = min(3, D + 1 - oz);
  for (int kz = kz0; kz < kz1; ++kz) {
    const int iz = oz - 1 + kz;
    __global const float* wk = wt + (cog * 9 + kz * 3) * cin * (3 * TCO);
    // Not unrolled: TH + 2 copies of the four row loops below took PoCL ~3.2 s of CPU to compile on a
    // first run, one copy ~1.6 s, and the 32 -> 1 heads ran no slower (kernel_bench conv3d/32x1, ~10%
    // faster by the minimum of 12): the row loop over cin is the work, its ky tests are uniform.
#pragma unroll 1
    for (int r_in = 0; r_in < TH + 2; ++r_in) {
      const int iy = oy0 - 1 + r_in;
      if (iy >= 0 && iy < H) {
        __global const storage_t* src = in + in_off + iz * plane + iy * W;
        if (mode == 0) {
          XROW_LOOP(0)
        } else if (mode == 1) {
          XROW_LOOP(1)
        } else if (mode == 2) {
          XROW_LOOP(2)
        } else {
          XROW_LOOP(3)
        }
      }
    }
  }

  const int nco = min(TCO, cout - cog * TCO);
#pragma unroll
  for (int g = 0; g < TCO; ++g) {
#pragma unroll
    for (int r = 0; r < TH; ++r)
#pragma unroll
    for (int b = 0; b < NV; ++b) {
      const int nx = min(16, W - ox0 - 16 * b);
      if (g < nco && oy0 + r < H && nx > 0) {
        const int o = ((cog * TCO + g) * D + oz) * plane + (oy0 + r) * W + ox0 + 16 * b;
        float16 v = acc[g][r][b];
        if (nx == 16) {
          if (RESIDUAL) v += OLOADN(16, 0, res + res_off + o);
          if (RELU) v = fmax(v, (float16)(0.0f));
          OSTOREN(16, v, 0, out + out_off + o);
        } else {
          float e[16];
          vstore16(v, 0, e);
          for (int j = 0; j < nx; ++j) {
            float x = e[j];
            if (RESIDUAL) x += OLOAD(res_off + o + j, res);
            if (RELU) x = fmax(x, 0.0f);
            OSTORE(x, out_off + o + j, out);
          }
        }
      }
    }
  }
  }  // oz
}

#endif  // XVEC
