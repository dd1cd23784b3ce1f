// 3x3x3 convolution, padding 1, dilation 1, stride STRIDE, with a fused epilogue
//   out = act(conv(in) + bias [+ residual])   (ReLU after the residual add)
// Tensors are dense C x D x H x W float32; every pointer comes with an element offset.
//
// Tiling: one work-item computes TCO output channels (one vector, lane = output channel) x TW output
// voxels along W. Weights are re-laid out by the host as [cout/TCO][cin][27][TCO] (zero-padded to a
// multiple of TCO), so one vector load gives the tile's weights for one (ci, tap); the input value is
// broadcast. On PoCL's CPU device the vector lanes are the SIMD lanes; no local memory, no barriers.
//
// NDRange: global = (ceil(OW / TW), OH, OD * ceil(cout / TCO)); gid2 = cog * OD + oz, so work-items
// that share a weight block are neighbours. Global sizes may be padded: items beyond the tensor exit.
//
// COST_VOLUME: the input is PSMNet's cost volume, never materialised. With C = cin / 2:
//   cost[ci][d][y][x] = x >= d ? left[ci][y][x] : 0            for ci <  C
//   cost[ci][d][y][x] = x >= d ? right[ci - C][y][x - d] : 0   for ci >= C
// where `in` holds left (C x H x W), `in2` holds right, and ID is the number of disparities.
//
// Options (-D): TCO in {1, 2, 4, 8, 16}, TW >= 1, STRIDE in {1, 2}, RELU, RESIDUAL, COST_VOLUME (0/1).

#ifndef TCO
#define TCO 16
#endif
#ifndef TW
#define TW 8
#endif
#ifndef STRIDE
#define STRIDE 1
#endif
#ifndef RELU
#define RELU 0
#endif
#ifndef RESIDUAL
#define RESIDUAL 0
#endif
#ifndef COST_VOLUME
#define COST_VOLUME 0
#endif

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#if TCO == 1
typedef float vec_t;
#define VLOAD(i, p) ((p)[i])
#else
typedef CAT(float, TCO) vec_t;
#define VLOAD(i, p) CAT(vload, TCO)(i, p)
#endif

// Input values along x needed by TW outputs: x = ox0 * STRIDE - 1 ... (ox0 + TW - 1) * STRIDE + 1.
#define NIN ((TW - 1) * STRIDE + 3)

__kernel void conv3d(__global const float* restrict in, int in_off,
                     __global const float* restrict in2, int in2_off,
                     __global const float* restrict wt, __global const float* restrict bias,
                     __global const float* res, int res_off,
                     __global float* out, int out_off,
                     int cin, int cout, int ID, int IH, int IW, int OD, int OH, int OW) {
  const int ox0 = (int)get_global_id(0) * TW;
  const int oy = (int)get_global_id(1);
  const int g2 = (int)get_global_id(2);
  const int cog = g2 / OD;
  const int oz = g2 - cog * OD;
  if (ox0 >= OW || oy >= OH || cog * TCO >= cout) return;

  const vec_t b = VLOAD(cog, bias);
  vec_t acc[TW];
#pragma unroll
  for (int t = 0; t < TW; ++t) acc[t] = b;

  const int iz0 = oz * STRIDE - 1;
  const int iy0 = oy * STRIDE - 1;
  const int ix0 = ox0 * STRIDE - 1;
  const int plane = IH * IW;
#if COST_VOLUME
  const int C = cin / 2;
  in += in_off;
  in2 += in2_off;
#else
  in += in_off;
  const int vol = ID * plane;
#endif
  __global const float* wp = wt + cog * cin * (27 * TCO);

  for (int ci = 0; ci < cin; ++ci) {
    for (int kz = 0; kz < 3; ++kz) {
      const int iz = iz0 + kz;
      if (iz < 0 || iz >= ID) {
        wp += 9 * TCO;
        continue;
      }
      for (int ky = 0; ky < 3; ++ky) {
        const int iy = iy0 + ky;
        if (iy < 0 || iy >= IH) {
          wp += 3 * TCO;
          continue;
        }
        // One input row segment, zero outside [lo, IW).
        float row[NIN];
#if COST_VOLUME
        // Disparity iz: left is visible at x >= iz; right is read shifted by iz.
        const int lo = max(iz, 0);
        __global const float* src = ci < C ? in + ci * plane + iy * IW : in2 + (ci - C) * plane + iy * IW - iz;
#else
        const int lo = 0;
        __global const float* src = in + ci * vol + iz * plane + iy * IW;
#endif
        if (ix0 >= lo && ix0 + NIN <= IW) {
#pragma unroll
          for (int j = 0; j < NIN; ++j) row[j] = src[ix0 + j];
        } else {
#pragma unroll
          for (int j = 0; j < NIN; ++j) {
            const int x = ix0 + j;
            row[j] = (x >= lo && x < IW) ? src[x] : 0.0f;
          }
        }
#pragma unroll
        for (int kx = 0; kx < 3; ++kx) {
          const vec_t w = VLOAD(kx, wp);
#pragma unroll
          for (int t = 0; t < TW; ++t) acc[t] = fma(w, (vec_t)(row[t * STRIDE + kx]), acc[t]);
        }
        wp += 3 * TCO;
      }
    }
  }

  // Epilogue: lanes are output channels co = cog * TCO + l, voxels ox0 + t.
  const int ovol = OD * OH * OW;
  const int obase = (cog * TCO) * ovol + (oz * OH + oy) * OW + ox0;
  const int nco = min(TCO, cout - cog * TCO);
  const int nt = min(TW, OW - ox0);
#pragma unroll
  for (int t = 0; t < TW; ++t) {
    if (t < nt) {
      float v[TCO];
#if TCO == 1
      v[0] = acc[t];
#else
      CAT(vstore, TCO)(acc[t], 0, v);
#endif
#pragma unroll
      for (int l = 0; l < TCO; ++l) {
        if (l < nco) {
          const int o = obase + l * ovol + t;
          float r = v[l];
#if RESIDUAL
          r += res[res_off + o];
#endif
#if RELU
          r = fmax(r, 0.0f);
#endif
          out[out_off + o] = r;
        }
      }
    }
  }
}
